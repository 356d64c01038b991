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
//! - [`cli`]: the `mvassoc synth` arguments;
//! - [`human`]: MakeHuman's CC0 bodies (shape, rig, skinning, walk cycle,
//!   clothes; `--bodies human`); [`raster`]: their triangles rasterised with
//!   four samples per pixel, and their shadows.
//!
//! Conventions of the written dataset:
//!
//! - frames are 0.5 s apart, ids 0, 5, 10, ...; `personID` is the person's
//!   index (stable over frames), `positionID` the grid cell of the feet;
//! - a box is the projected body's horizontal extent mirrored about the
//!   projected foot point, from the top of the head down to the foot point:
//!   its bottom-centre is the foot (within rounding), like WILDTRACK's
//!   cylinder-based boxes, and it includes occluded parts; with `--bodies
//!   human` it is the projection of the whole mesh's extremes, and the foot
//!   point is between the ankles; a view gets all -1
//!   when the body is (partly) behind the camera, the box misses the image,
//!   or fewer than 10% of the body's pixels are visible (`visibility.csv`
//!   gives each box's visible fraction);
//! - calibrations are WILDTRACK's own, intrinsics scaled to `--size`;
//!   `mvassoc-synth.json` at the root records the size and the rendered
//!   cameras, and `Dataset::open` honours it. With `--cameras`, the other
//!   views have no images and no boxes;
//! - output depends only on the arguments (not on threads or time): the
//!   same arguments give byte-identical files.

pub mod calib;
pub mod cli;
pub mod dataset;
pub mod detector;
pub mod human;
pub mod raster;
pub mod render;
pub mod scene;
pub mod texture;

pub use calib::{wildtrack_cameras, NATIVE_SIZE, NUM_CAMERAS};
pub use dataset::{body_box, frame_id, render_dataset, render_frame, FrameRender, SynthConfig, SynthError, METADATA_FILE};
pub use render::{Photometry, ViewRender};
pub use scene::Scene;
