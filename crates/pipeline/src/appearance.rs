//! A person's appearance from its boxes' own pixels (docs/METHOD.md §9.2):
//! colour histograms of the head, the torso and the legs
//! ([`mvassoc_assoc::appearance::Colours`]), read in the box's middle columns
//! (its sides are background). Histograms, not mean colours: a neighbour's arm
//! or the background at a jittered edge moves a mean, and a mean cannot tell a
//! patterned top from a plain one.

use image::RgbImage;
pub use mvassoc_assoc::appearance::Colours;
use mvassoc_assoc::appearance::{bin, STRIPES};
use mvassoc_datasets::{CameraIndex, Dataset, FrameAnnotations};
use mvassoc_geometry::PixelBox;
use sha2::{Digest, Sha256};
use std::path::Path;

/// One frame's colours: per camera (0-based), per box (`None`: not readable).
pub type FrameColours = Vec<Vec<Option<Colours>>>;

/// The rows of a box's height (fractions from its top) of the head, the
/// torso and the legs, and the middle columns (fractions of its width) they
/// are read in.
const ROWS: [(f64, f64); STRIPES] = [(0.0, 0.2), (0.2, 0.5), (0.55, 0.9)];
const COLUMNS: (f64, f64) = (0.3, 0.7);

/// The colours of the person in box `b` of `img` (`None` when a stripe has
/// fewer than 4 pixels inside the image).
pub fn colours(img: &RgbImage, b: &PixelBox) -> Option<Colours> {
    let (w, h) = (b.xmax - b.xmin, b.ymax - b.ymin);
    let x0 = (b.xmin + COLUMNS.0 * w).max(0.0) as u32;
    let x1 = ((b.xmin + COLUMNS.1 * w).min(img.width() as f64)).max(0.0) as u32;
    let mut bins: [Vec<usize>; STRIPES] = Default::default();
    for (part, out) in ROWS.iter().zip(bins.iter_mut()) {
        let y0 = (b.ymin + part.0 * h).max(0.0) as u32;
        let y1 = ((b.ymin + part.1 * h).min(img.height() as f64)).max(0.0) as u32;
        if x1 <= x0 || y1 <= y0 || (x1 - x0) * (y1 - y0) < 4 {
            return None;
        }
        for y in y0..y1 {
            for x in x0..x1 {
                out.push(bin(img.get_pixel(x, y).0));
            }
        }
    }
    Colours::from_bins([&bins[0], &bins[1], &bins[2]])
}

/// Each box's colours over a run: per frame of `annotations`, per camera of
/// the dataset (0-based), per box in `boxes_in` order; `None` where a box's
/// parts are not in the image. The frames are read once and the colours
/// kept in `cache` (`<cache>/colours/`, one file per frame and camera, keyed
/// by the image's stamp and the boxes), so that a second run reads no image.
pub fn run_colours(ds: &Dataset, annotations: &[FrameAnnotations], cache: Option<&Path>) -> anyhow::Result<Vec<FrameColours>> {
    use rayon::prelude::*;
    let n = ds.num_cameras();
    let jobs: Vec<(usize, usize)> = (0..annotations.len()).flat_map(|t| (0..n).map(move |c| (t, c))).collect();
    let done: Vec<Vec<Option<Colours>>> = jobs
        .par_iter()
        .map(|&(t, c)| -> anyhow::Result<Vec<Option<Colours>>> {
            let ann = &annotations[t];
            let cam = CameraIndex(c);
            let boxes: Vec<PixelBox> = ann.boxes_in(cam).into_iter().map(|x| x.1).collect();
            if boxes.is_empty() {
                return Ok(Vec::new());
            }
            let path = ds.image_path(cam, ann.frame);
            let file = cache.map(|dir| {
                let mut h = Sha256::new();
                h.update(format!("colours/{VERSION}|{}|", crate::cache::file_stamp(&path)).as_bytes());
                for b in &boxes {
                    h.update(format!("{:?},{:?},{:?},{:?};", b.xmin, b.ymin, b.xmax, b.ymax).as_bytes());
                }
                dir.join("colours").join(format!("{}.json", &crate::cache::hex(&h.finalize())[..32]))
            });
            if let Some(f) = &file {
                // A damaged entry is read again from the image.
                if let Some(v) = std::fs::read(f).ok().and_then(|b| serde_json::from_slice::<Vec<Option<Colours>>>(&b).ok()).filter(|v| v.len() == boxes.len()) {
                    return Ok(v);
                }
            }
            let img = image::open(&path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?.to_rgb8();
            let v: Vec<Option<Colours>> = boxes.iter().map(|b| colours(&img, b)).collect();
            if let Some(f) = &file {
                if let Some(d) = f.parent() {
                    let _ = std::fs::create_dir_all(d);
                }
                // The cache only saves time: a failed write is read again next run.
                let _ = mvassoc_datasets::io::write_atomic(f, &serde_json::to_vec(&v)?);
            }
            Ok(v)
        })
        .collect::<anyhow::Result<_>>()?;
    let mut out = vec![Vec::with_capacity(n); annotations.len()];
    for ((t, _), v) in jobs.into_iter().zip(done) {
        out[t].push(v);
    }
    Ok(out)
}

/// The version of [`colours`]: part of every cache key.
const VERSION: u32 = 2;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stripes_histograms_read_the_middle_columns_only() {
        // A 40 x 100 person at (20, 10): head rows 10-30 brown, torso rows
        // 30-60 red with a white stripe, leg rows 65-100 blue, the box's side
        // columns and the rest background grey.
        let brown = [120, 70, 30];
        let (red, white, blue) = ([220, 10, 10], [255, 255, 255], [10, 10, 200]);
        let mut img = RgbImage::from_pixel(100, 120, image::Rgb([90, 90, 90]));
        for y in 10..110 {
            for x in 32..48 {
                let c = match y {
                    10..30 => brown,
                    45..48 => white,
                    30..60 => red,
                    65..100 => blue,
                    _ => [90, 90, 90],
                };
                img.put_pixel(x, y, image::Rgb(c));
            }
        }
        let b = PixelBox { xmin: 20.0, ymin: 10.0, xmax: 60.0, ymax: 110.0 };
        let c = colours(&img, &b).unwrap();
        // Head rows 10-30: all brown. Torso rows 30-60: 3 of 30 white.
        // Legs rows 65-100 (0.55-0.9 of the height): all blue.
        assert_eq!(c.stripes[0][bin(brown)], 1.0);
        assert!((c.stripes[1][bin(white)] - 0.1).abs() < 1e-6 && (c.stripes[1][bin(red)] - 0.9).abs() < 1e-6);
        assert_eq!(c.stripes[2][bin(blue)], 1.0);
        // Outside the image, or too small: nothing.
        assert_eq!(colours(&img, &PixelBox { xmin: 300.0, ymin: 10.0, xmax: 340.0, ymax: 110.0 }), None);
        assert_eq!(colours(&img, &PixelBox { xmin: 20.0, ymin: 10.0, xmax: 22.0, ymax: 13.0 }), None);
    }
}
