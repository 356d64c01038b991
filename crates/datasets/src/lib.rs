//! Datasets in the WILDTRACK layout: calibrations (both XML styles of the
//! family), per-frame person annotations, frame discovery, and the ground
//! grid of each dataset kind (WILDTRACK, MultiviewX).
//!
//! Camera indices are 0-based here ([`CameraIndex`]); the CLI speaks the
//! paper's 1-based numbers and converts with [`CameraIndex::from_one_based`].

#![warn(missing_docs)]

mod annotations;
mod calibration;
mod dataset;
mod description;
mod detections;
mod error;
pub mod io;
pub mod scene;

pub use annotations::{parse_annotations, write_annotations, FrameAnnotations, Person};
pub use calibration::{parse_extrinsics, parse_intrinsics, write_extrinsics, write_intrinsics};
pub use dataset::{load_cameras, load_rgb, CameraIndex, Dataset, FrameId};
pub use description::{DatasetDescription, DatasetKind};
pub use detections::{parse_mot, Detection, Detections};
pub use error::DatasetError;
