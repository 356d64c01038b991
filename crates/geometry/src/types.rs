use nalgebra::{Matrix3, Point2, Point3};
use std::fmt;
use std::str::FromStr;

/// A pixel position (OpenCV convention: the centre of the top-left pixel is (0, 0)).
pub type Pixel = Point2<f64>;
/// A world point in the dataset's unit (cm for WILDTRACK, m for MultiviewX), Z up.
pub type WorldPoint = Point3<f64>;

/// The size of an image in pixels. Every camera carries the size its
/// intrinsics refer to, so native and working resolutions cannot be mixed up.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ImageSize {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
}

impl ImageSize {
    /// A size of `width` x `height` pixels.
    pub const fn new(width: u32, height: u32) -> Self {
        Self { width, height }
    }

    /// Whether a pixel lies on the image (pixel centres 0..w-1, so the image
    /// covers [-0.5, w - 0.5) x [-0.5, h - 0.5)).
    pub fn contains(&self, p: &Pixel) -> bool {
        p.x >= -0.5 && p.y >= -0.5 && p.x < self.width as f64 - 0.5 && p.y < self.height as f64 - 0.5
    }
}

impl fmt::Display for ImageSize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

impl FromStr for ImageSize {
    type Err = String;
    /// Parses `WxH`, e.g. `1280x720`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (w, h) = s
            .split_once(['x', 'X'])
            .ok_or_else(|| format!("size '{s}' is not of the form WxH (e.g. 1280x720)"))?;
        let parse = |v: &str| {
            v.trim()
                .parse::<u32>()
                .ok()
                .filter(|&n| n > 0)
                .ok_or_else(|| format!("size '{s}': '{v}' is not a positive integer"))
        };
        Ok(Self::new(parse(w)?, parse(h)?))
    }
}

/// The change of pixel coordinates when an image is resized from one size to
/// another. Resampling maps pixel *areas*, so with OpenCV's pixel-centre
/// convention a pixel x goes to `s (x + 0.5) - 0.5`, not `s x`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resize {
    /// The size pixels are given in.
    pub from: ImageSize,
    /// The size they are mapped to.
    pub to: ImageSize,
}

impl Resize {
    /// The change of coordinates from images of size `from` to size `to`.
    pub fn new(from: ImageSize, to: ImageSize) -> Self {
        Self { from, to }
    }
    /// The scale factors `(to.width / from.width, to.height / from.height)`.
    pub fn scale(&self) -> (f64, f64) {
        (
            self.to.width as f64 / self.from.width as f64,
            self.to.height as f64 / self.from.height as f64,
        )
    }
    /// The 3x3 matrix of the change of coordinates (left-multiplies K).
    pub fn matrix(&self) -> Matrix3<f64> {
        let (sx, sy) = self.scale();
        Matrix3::new(sx, 0.0, 0.5 * sx - 0.5, 0.0, sy, 0.5 * sy - 0.5, 0.0, 0.0, 1.0)
    }
    /// Maps a pixel: `s (x + 0.5) - 0.5` on each axis.
    pub fn apply(&self, p: &Pixel) -> Pixel {
        let (sx, sy) = self.scale();
        Pixel::new(sx * (p.x + 0.5) - 0.5, sy * (p.y + 0.5) - 0.5)
    }
    /// The change of coordinates back from `to` to `from`.
    pub fn inverse(&self) -> Resize {
        Resize::new(self.to, self.from)
    }
    /// Maps a box by its two corners (boxes are resized like images).
    pub fn apply_box(&self, b: &PixelBox) -> PixelBox {
        let lo = self.apply(&Pixel::new(b.xmin, b.ymin));
        let hi = self.apply(&Pixel::new(b.xmax, b.ymax));
        PixelBox { xmin: lo.x, ymin: lo.y, xmax: hi.x, ymax: hi.y }
    }
}

/// An axis-aligned box in pixels (inclusive pixel-centre bounds, as WILDTRACK
/// writes them). It may extend past the image border.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PixelBox {
    /// Left edge (smallest column).
    pub xmin: f64,
    /// Top edge (smallest row).
    pub ymin: f64,
    /// Right edge (largest column).
    pub xmax: f64,
    /// Bottom edge (largest row: the feet, for a person).
    pub ymax: f64,
}

impl PixelBox {
    /// Whether the point lies in the box, edges included.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.xmin && x <= self.xmax && y >= self.ymin && y <= self.ymax
    }
    /// The middle of the bottom edge: where the person's feet touch the ground.
    pub fn bottom_centre(&self) -> Pixel {
        Pixel::new(0.5 * (self.xmin + self.xmax), self.ymax)
    }
    /// Bottom minus top (a person's height in the image).
    pub fn height(&self) -> f64 {
        self.ymax - self.ymin
    }
    /// Width times height (0 for an empty box).
    pub fn area(&self) -> f64 {
        (self.xmax - self.xmin).max(0.0) * (self.ymax - self.ymin).max(0.0)
    }
    /// The area both boxes cover.
    pub fn intersection_area(&self, o: &PixelBox) -> f64 {
        let w = (self.xmax.min(o.xmax) - self.xmin.max(o.xmin)).max(0.0);
        let h = (self.ymax.min(o.ymax) - self.ymin.max(o.ymin)).max(0.0);
        w * h
    }
    /// Intersection over union with another box (0 when both are empty).
    pub fn iou(&self, o: &PixelBox) -> f64 {
        let inter = self.intersection_area(o);
        let union = self.area() + o.area() - inter;
        if union > 0.0 {
            inter / union
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_sizes() {
        assert_eq!("1280x720".parse::<ImageSize>().unwrap(), ImageSize::new(1280, 720));
        assert!("1280".parse::<ImageSize>().is_err());
        assert!("0x720".parse::<ImageSize>().is_err());
        assert!("ax7".parse::<ImageSize>().is_err());
    }

    #[test]
    fn resize_maps_pixel_areas() {
        let r = Resize::new(ImageSize::new(1920, 1080), ImageSize::new(1280, 720));
        // The image borders map onto each other.
        let p = r.apply(&Pixel::new(-0.5, -0.5));
        assert!((p.x + 0.5).abs() < 1e-12 && (p.y + 0.5).abs() < 1e-12);
        let q = r.apply(&Pixel::new(1919.5, 1079.5));
        assert!((q.x - 1279.5).abs() < 1e-12 && (q.y - 719.5).abs() < 1e-12);
        let back = r.inverse().apply(&q);
        assert!((back.x - 1919.5).abs() < 1e-9);
        // The matrix form agrees with the point form.
        let m = r.matrix() * nalgebra::Vector3::new(100.0, 200.0, 1.0);
        let a = r.apply(&Pixel::new(100.0, 200.0));
        assert!((m.x - a.x).abs() < 1e-12 && (m.y - a.y).abs() < 1e-12);
    }

    #[test]
    fn iou_of_boxes() {
        let a = PixelBox { xmin: 0.0, ymin: 0.0, xmax: 10.0, ymax: 10.0 };
        let b = PixelBox { xmin: 5.0, ymin: 0.0, xmax: 15.0, ymax: 10.0 };
        assert!((a.iou(&b) - 50.0 / 150.0).abs() < 1e-12);
        assert_eq!(a.iou(&a), 1.0);
    }
}
