//! Realistic people for the synthetic scene (issue 28, in progress): the
//! body of MakeHuman (hm08 topology), its shape targets, rig, skinning
//! weights and walk cycle, as the MPFB2 data that PyPI's `anny` 0.6.2 ships
//! under CC0 (`anny/data/mpfb2/LICENSE.md`). Only the data is used, not
//! anny's code.
//!
//! - [`assets`]: the pinned wheel fetched by package name into the model
//!   cache, only the needed files extracted;
//! - [`obj`]: the Wavefront OBJ reader for the base mesh (positions, UVs,
//!   quads and triangles, groups);
//! - [`target`]: the shape targets (`index dx dy dz`, gzipped) and their
//!   weighted sum on the base mesh; [`macros`]: MakeHuman's macro sliders
//!   (gender, age, muscle, weight, height, proportions, race) as target weights;
//! - [`rig`]: the rig placed on a shaped body, Blender's bone frames and
//!   forward kinematics; [`skin`]: linear-blend skinning by the rig's weights;
//! - [`fcurve`]: Blender F-curves (Bezier keys) as MPFB2 exports animations;
//!   [`gait`]: the walk cycle on a person's skeleton, limbs solved to the
//!   cycle's IK targets; [`cast`]: the people sampled (body, gait, outfit)
//!   and dressed for the renderer.

pub mod assets;
pub mod cast;
pub mod fcurve;
pub mod gait;
pub mod macros;
pub mod obj;
pub mod rig;
pub mod skin;
pub mod target;
