//! Side-by-side pictures of correspondences.

use image::{GrayImage, Rgb, RgbImage};

use crate::Correspondence;

/// Anything that can be shown as one half of a match picture.
pub trait AsRgb {
    fn to_rgb(&self) -> RgbImage;
}

impl AsRgb for RgbImage {
    fn to_rgb(&self) -> RgbImage {
        self.clone()
    }
}

impl AsRgb for GrayImage {
    fn to_rgb(&self) -> RgbImage {
        image::DynamicImage::ImageLuma8(self.clone()).to_rgb8()
    }
}

/// Colour of a confidence in [0, 1]: red (0) through yellow to green (1).
pub fn confidence_colour(c: f32) -> Rgb<u8> {
    let c = if c.is_finite() { c.clamp(0.0, 1.0) } else { 0.0 };
    let (r, g) = if c < 0.5 { (1.0, 2.0 * c) } else { (2.0 * (1.0 - c), 1.0) };
    Rgb([(255.0 * r) as u8, (255.0 * g) as u8, 40])
}

fn blend(img: &mut RgbImage, x: i64, y: i64, col: Rgb<u8>, alpha: f32) {
    if x < 0 || y < 0 || x >= img.width() as i64 || y >= img.height() as i64 {
        return;
    }
    let p = img.get_pixel_mut(x as u32, y as u32);
    for k in 0..3 {
        p.0[k] = (p.0[k] as f32 * (1.0 - alpha) + col.0[k] as f32 * alpha).round() as u8;
    }
}

/// Anti-aliasing-free line (DDA), alpha-blended.
fn line(img: &mut RgbImage, a: [f32; 2], b: [f32; 2], col: Rgb<u8>, alpha: f32) {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let n = dx.abs().max(dy.abs()).ceil().max(1.0) as usize;
    if n > 100_000 || !(dx.is_finite() && dy.is_finite()) {
        return;
    }
    for i in 0..=n {
        let t = i as f32 / n as f32;
        blend(img, (a[0] + t * dx).round() as i64, (a[1] + t * dy).round() as i64, col, alpha);
    }
}

fn dot(img: &mut RgbImage, p: [f32; 2], col: Rgb<u8>) {
    let (x, y) = (p[0].round() as i64, p[1].round() as i64);
    for oy in -1..=1 {
        for ox in -1..=1 {
            blend(img, x + ox, y + oy, col, 1.0);
        }
    }
}

/// Image `a` left, image `b` right (top-aligned, black padding), each
/// correspondence drawn as a line from `pa` to `pb` coloured by its confidence
/// (red = 0, yellow = 0.5, green = 1), lowest confidences drawn first.
pub fn draw_matches<A: AsRgb + ?Sized, B: AsRgb + ?Sized>(a: &A, b: &B, matches: &[Correspondence]) -> RgbImage {
    let (ia, ib) = (a.to_rgb(), b.to_rgb());
    let (w, h) = (ia.width() + ib.width(), ia.height().max(ib.height()));
    let mut out = RgbImage::new(w, h);
    image::imageops::replace(&mut out, &ia, 0, 0);
    image::imageops::replace(&mut out, &ib, ia.width() as i64, 0);
    let off = ia.width() as f32;
    let mut order: Vec<&Correspondence> = matches.iter().collect();
    order.sort_by(|x, y| x.confidence.total_cmp(&y.confidence));
    for m in order {
        let col = confidence_colour(m.confidence);
        let pb = [m.pb[0] + off, m.pb[1]];
        line(&mut out, m.pa, pb, col, 0.6);
        dot(&mut out, m.pa, col);
        dot(&mut out, pb, col);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_by_side_with_coloured_lines() {
        let a = GrayImage::from_pixel(20, 10, image::Luma([0]));
        let b = GrayImage::from_pixel(30, 12, image::Luma([0]));
        let m = [Correspondence { pa: [5.0, 5.0], pb: [5.0, 5.0], confidence: 1.0 }];
        let img = draw_matches(&a, &b, &m);
        assert_eq!(img.dimensions(), (50, 12));
        assert_eq!(*img.get_pixel(5, 5), confidence_colour(1.0));
        assert_eq!(*img.get_pixel(25, 5), confidence_colour(1.0));
        assert_ne!(*img.get_pixel(15, 5), Rgb([0, 0, 0]));
        assert_eq!(*img.get_pixel(15, 0), Rgb([0, 0, 0]));
        assert_eq!(confidence_colour(0.0), Rgb([255, 0, 40]));
    }
}
