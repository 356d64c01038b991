//! Frames at working resolution: colour image resized from native (each matcher makes its
//! own one-channel input from it, `Matcher::input`, docs/METHOD.md §1.4), and the annotated
//! boxes scaled by the same factors (docs/METHOD.md §1.1).

use anyhow::Result;
use image::{imageops, RgbImage};
use mvassoc_datasets::{CameraIndex, Dataset, FrameAnnotations, FrameId};
use mvassoc_geometry::{ImageSize, PixelBox, Resize};

/// One camera's view of one frame at working resolution.
#[derive(Clone, Debug)]
pub struct View {
    pub rgb: RgbImage,
}

/// Loads a camera's frame and resizes it to `size` (bilinear, i.e. a
/// triangle filter that averages over pixel areas when shrinking).
pub fn load_view(ds: &Dataset, c: CameraIndex, f: FrameId, size: ImageSize) -> Result<View> {
    let native = ds.load_image(c, f)?;
    let rgb = if (native.width(), native.height()) == (size.width, size.height) {
        native
    } else {
        imageops::resize(&native, size.width, size.height, imageops::FilterType::Triangle)
    };
    Ok(View { rgb })
}

/// The boxes of a view at working resolution, with the personID of each
/// (for scoring only).
pub fn boxes_at(ann: &FrameAnnotations, c: CameraIndex, resize: &Resize) -> (Vec<PixelBox>, Vec<i64>) {
    ann.boxes_in(c).into_iter().map(|(k, b)| (resize.apply_box(&b), ann.persons[k].person_id)).unzip()
}
