//! The paper's method run over a dataset (docs/METHOD.md §1-§2): per camera pair the
//! plane homography and overlap masks, matching at working resolution with
//! an on-disk correspondence cache, box masses and affinities (M4, M5, G and
//! their products), assignment, scoring, the 48-configuration sweep, and the
//! figures and report files.
//!
//! Data flows one way: [`views`] (dataset frames at working resolution) ->
//! [`pair`] (homography, masks) -> [`matching`] (cached correspondences) ->
//! [`method`] (affinity, assignment, metrics) -> [`sweep`] / [`figures`].

pub mod appearance;
pub mod associate;
pub mod associate_figures;
pub mod cache;
pub mod figures;
pub mod frame_graph;
pub mod matching;
pub mod method;
pub mod online;
pub mod pair;
pub mod remote;
pub mod run;
pub mod sweep;
pub mod views;
