//! Datasets in the WILDTRACK layout: calibrations (both XML styles of the
//! family, FileStorage YAML, lens distortion, `cameras.json`), per-frame person annotations, frame discovery, and the ground
//! grid of each dataset kind (WILDTRACK, MultiviewX).
//!
//! Camera indices are 0-based here ([`CameraIndex`]); the CLI speaks the
//! paper's 1-based numbers and converts with [`CameraIndex::from_one_based`].

#![warn(missing_docs)]

mod annotations;
mod calibration;
pub mod cameras_json;
mod dataset;
mod description;
mod detections;
mod error;
mod ids;
pub mod filestorage;
pub mod identities;
pub mod io;
pub mod scene;

pub use annotations::{parse_annotations, write_annotations, FrameAnnotations, Person};
pub use calibration::{
    distortion_from_opencv, parse_extrinsics, parse_intrinsics, read_intrinsics, write_extrinsics, write_intrinsics, Intrinsics,
};
pub use cameras_json::{read_cameras_json, write_cameras_json, GroundGrid, RigCalibration};
pub use dataset::{intrinsic_dir, load_cameras, load_cameras_from, load_rgb, Dataset, CAMERAS_JSON_FILE, SYNTH_METADATA_FILE};
pub use ids::{CameraIndex, FrameId};
pub use description::{DatasetDescription, DatasetKind};
pub use detections::{parse_mot, Detection, Detections, SIMULATED_SOURCES_DIR};
pub use error::DatasetError;
