//! `mvassoc synth`: a deterministic CPU renderer of a synthetic pedestrian
//! scene seen by the seven WILDTRACK cameras, written in the exact WILDTRACK
//! layout (`Image_subsets/C1..C7/%08d.png`, `annotations_positions/%08d.json`,
//! `calibrations/{intrinsic_zero,extrinsic}/*.xml`). It is the product's
//! embedded default dataset.
//!
//! - [`scene`]: the set (ground, facades, street furniture), the people's
//!   looks and their collision-free walks;
//! - [`render`]: the per-pixel ray caster with depth test, Lambertian sun,
//!   shadows, per-camera photometry and sensor noise;
//! - [`dataset`]: [`SynthConfig`], [`render_frame`] (in memory, with person-id
//!   and depth buffers for tests) and [`render_dataset`] (atomic files);
//! - [`cli`]: the `mvassoc synth` arguments.

pub mod calib;
pub mod cli;
pub mod dataset;
pub mod render;
pub mod scene;
pub mod texture;

pub use calib::{wildtrack_cameras, NATIVE_SIZE, NUM_CAMERAS};
pub use dataset::{body_box, frame_id, render_dataset, render_frame, FrameRender, SynthConfig, SynthError, METADATA_FILE};
pub use render::{Photometry, ViewRender};
pub use scene::Scene;
