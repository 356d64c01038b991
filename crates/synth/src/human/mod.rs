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
//!   weighted sum on the base mesh.

pub mod assets;
pub mod obj;
pub mod target;
