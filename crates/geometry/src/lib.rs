//! Camera geometry for mvassoc: pinhole cameras (K, R, t) with explicit image
//! sizes and optional OpenCV lens distortion, projection and back-projection onto horizontal planes, plane-induced
//! homographies between two views (closed form and the paper's grid + RANSAC
//! fit), and a general robust `find_homography`.
//!
//! Conventions: world points are in the dataset's own unit (cm for WILDTRACK),
//! Z up; pixels follow OpenCV (the centre of the top-left pixel is (0, 0)).

#![warn(missing_docs)]

mod camera;
mod distortion;
mod homography;
mod perturb;
mod types;

pub use camera::{rodrigues, rotation_to_rvec, Camera, MAX_INTRINSIC};
pub use distortion::Distortion;
pub use homography::{
    find_homography, find_homography_with, fit_homography_weighted, homography_from_4, max_transfer_difference,
    paper_homography, plane_homography, Homography, HomographyFit, RansacOptions,
};
pub use perturb::{perturb_camera, perturb_rig, CalibrationError};
pub use types::{ImageSize, Pixel, PixelBox, Resize, WorldPoint};

/// Errors of this crate; each says what is wrong with the input.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GeometryError {
    /// The configuration has no (unique) answer: a singular matrix, collinear
    /// or too few points, views that do not overlap.
    #[error("degenerate geometry: {0}")]
    Degenerate(String),
    /// An input holds NaN or infinity.
    #[error("non-finite value: {0}")]
    NonFinite(String),
}
