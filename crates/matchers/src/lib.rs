//! Learned two-view matchers: one-channel float images (each matcher's own conversion of
//! the colour image, [`Matcher::input`]) and optional overlap masks in, pixel
//! correspondences with a confidence in [0, 1] out.
//!
//! Coordinates everywhere in this crate are pixels of the images passed in,
//! OpenCV convention: the centre of the top-left pixel is (0, 0).
//!
//! Stage timings are `tracing` spans (`loftr` > `backbone`, `coarse_transformer`,
//! `coarse_matching`, `fine`; `xfeat` > `detect`, `match`; `aliked_lightglue` > `aliked`
//! (> `dense`, `keypoints`, `descriptors`), `lightglue`): free without a subscriber; the
//! `mvassoc` binary prints them when `MVASSOC_TRACE` is set. Tuning knobs: [`knobs`].

pub mod aliked;
pub mod conv;
pub mod disk;
pub mod draw;
pub mod knobs;
pub mod lightglue;
pub mod loftr;
pub mod weights;
pub mod xfeat;

pub use mvassoc_correspondence::{
    filter_for_boxes, in_any_box, BoxesAB, Correspondence, GrayImage, Grayscale, Mask, MatchError,
    Matcher, MatcherImage, PixelBox, PreparedView, RgbImage,
};

/// A candle error as a [`MatchError`], at the edge of the functions that return one.
/// (`MatchError` lives in the light shared crate, which does not know candle, and the orphan
/// rule forbids `impl From<candle_core::Error> for MatchError` here: the kernels keep
/// `candle_core::Result` and convert once with `.map_err(model_err)`.)
pub(crate) fn model_err(e: candle_core::Error) -> MatchError {
    MatchError::Model(e.to_string())
}

/// The compute device for the neural matchers: `"cpu"` (default), `"cuda"` /
/// `"cuda:N"` (needs the crate's `cuda` feature), or `"auto"` (CUDA device 0
/// when available, else the CPU).
pub fn select_device(spec: &str) -> Result<candle_core::Device, MatchError> {
    use candle_core::Device;
    let spec = spec.trim().to_ascii_lowercase();
    match spec.as_str() {
        "" | "cpu" => Ok(Device::Cpu),
        "auto" => Ok(Device::cuda_if_available(0).unwrap_or(Device::Cpu)),
        s if s == "cuda" || s.starts_with("cuda:") => {
            let ord = s.strip_prefix("cuda:").map(|n| n.parse::<usize>()).unwrap_or(Ok(0));
            let ord = ord.map_err(|_| MatchError::Model(format!("bad device '{spec}'")))?;
            Device::new_cuda(ord).map_err(|e| {
                MatchError::Model(format!("CUDA device {ord} unavailable ({e}); build with `--features cuda`"))
            })
        }
        _ => Err(MatchError::Model(format!("unknown device '{spec}' (cpu, cuda, cuda:N, auto)"))),
    }
}
