//! The vocabulary every mvassoc crate shares: pixel [`Correspondence`]s between two views,
//! the overlap [`Mask`]s that restrict where a matcher looks, person boxes ([`BoxesAB`],
//! [`PixelBox`]) and the [`Matcher`] trait with its [`MatchError`].
//!
//! The neural matchers (`mvassoc-matchers`) implement [`Matcher`]; association, evaluation
//! and the pipeline only need these types, so they depend on this crate and build without
//! the neural stack.
//!
//! Coordinates are pixels of the images matched, OpenCV convention: the centre of the
//! top-left pixel is (0, 0).
//!
//! ```
//! use mvassoc_correspondence::{filter_for_boxes, BoxesAB, Correspondence, PixelBox};
//!
//! let c = |x: f32| Correspondence { pa: [x, 5.0], pb: [x, 5.0], confidence: 0.9 };
//! let person = [PixelBox { xmin: 0.0, ymin: 0.0, xmax: 10.0, ymax: 10.0 }];
//! let kept = filter_for_boxes(vec![c(3.0), c(20.0)], BoxesAB { a: &person, b: &[] });
//! assert_eq!(kept, vec![c(3.0)]);
//! ```

#![warn(missing_docs)]

use std::fmt;

/// A grayscale image at working resolution, row-major, one byte per pixel.
pub use image::GrayImage;
/// An axis-aligned person box in pixels, inclusive bounds (see [`in_any_box`]).
pub use mvassoc_geometry::PixelBox;

/// A boolean mask over an image: `true` where the matcher may look.
#[derive(Clone, Debug, PartialEq)]
pub struct Mask {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major, `width * height` entries.
    pub data: Vec<bool>,
}

impl Mask {
    /// A mask that lets the matcher look everywhere.
    pub fn full(width: u32, height: u32) -> Self {
        Self { width, height, data: vec![true; (width * height) as usize] }
    }
    /// The value at pixel `(x, y)`; panics outside the mask.
    pub fn get(&self, x: u32, y: u32) -> bool {
        self.data[(y * self.width + x) as usize]
    }
    /// Whether a sub-pixel position (OpenCV convention) falls on a `true` pixel.
    pub fn contains(&self, x: f32, y: f32) -> bool {
        let (xi, yi) = (x.round(), y.round());
        if xi < 0.0 || yi < 0.0 || xi >= self.width as f32 || yi >= self.height as f32 {
            return false;
        }
        self.get(xi as u32, yi as u32)
    }
}

/// One correspondence between view a and view b.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    /// Pixel in image a (OpenCV convention).
    pub pa: [f32; 2],
    /// Pixel in image b (OpenCV convention).
    pub pb: [f32; 2],
    /// Match confidence in [0, 1].
    pub confidence: f32,
}

/// Errors a matcher reports.
#[derive(Debug, thiserror::Error)]
pub enum MatchError {
    /// The weights are missing, unreadable or do not fit the model.
    #[error("{0}")]
    Weights(String),
    /// The images (or masks) have sizes the matcher cannot take.
    #[error("image size mismatch: {0}")]
    Size(String),
    /// The model failed while running (tensor errors, devices).
    #[error("model error: {0}")]
    Model(String),
}

/// A two-view matcher.
pub trait Matcher: Send + Sync {
    /// Short name, e.g. `xfeat-sparse`.
    fn name(&self) -> &str;
    /// A string that changes whenever the output could change (weights hash,
    /// configuration, mode). Used as part of correspondence cache keys.
    fn fingerprint(&self) -> String;
    /// Match two grayscale images. `masks`, when given, restrict where
    /// correspondences may lie (docs/METHOD.md §1.3); each mask has its image's size.
    fn match_pair(
        &self,
        a: &GrayImage,
        b: &GrayImage,
        masks: Option<(&Mask, &Mask)>,
    ) -> Result<Vec<Correspondence>, MatchError>;
    /// Only the correspondences that can count for person boxes (docs/METHOD.md §1.5-1.7: a
    /// correspondence carries mass when `pa` lies in a box of view a or `pb` in a box of view
    /// b): [`filter_for_boxes`] of [`Self::match_pair`]'s output. Matchers that can skip the
    /// work elsewhere (LoFTR's fine stage) override it; the result must stay the same.
    fn match_pair_for_boxes(
        &self,
        a: &GrayImage,
        b: &GrayImage,
        masks: Option<(&Mask, &Mask)>,
        boxes: BoxesAB,
    ) -> Result<Vec<Correspondence>, MatchError> {
        Ok(filter_for_boxes(self.match_pair(a, b, masks)?, boxes))
    }
}

impl fmt::Debug for dyn Matcher {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Matcher({})", self.name())
    }
}

/// The person boxes of view a and of view b of a pair (inclusive, OpenCV pixels).
#[derive(Clone, Copy, Debug)]
pub struct BoxesAB<'a> {
    /// Boxes of view a.
    pub a: &'a [PixelBox],
    /// Boxes of view b.
    pub b: &'a [PixelBox],
}

/// Whether `p` lies in one of `boxes` (edges included; compared in f64, into which `p`
/// converts exactly). Every box test of the matchers goes through here, so a matcher's
/// shortcut and the filter of its output agree on the edges.
pub fn in_any_box(p: [f32; 2], boxes: &[PixelBox]) -> bool {
    let (x, y) = (f64::from(p[0]), f64::from(p[1]));
    boxes.iter().any(|b| b.contains(x, y))
}

/// The correspondences whose `pa` lies in a box of view a or whose `pb` lies in a box of
/// view b, in their order.
pub fn filter_for_boxes(mut v: Vec<Correspondence>, boxes: BoxesAB) -> Vec<Correspondence> {
    v.retain(|c| in_any_box(c.pa, boxes.a) || in_any_box(c.pb, boxes.b));
    v
}
