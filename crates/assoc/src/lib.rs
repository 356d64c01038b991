#![warn(missing_docs)]
//! Association and evaluation: box-to-box affinity matrices between two
//! views, their optimal assignment (Hungarian method with the tau gate of
//! docs/METHOD.md §1.8), the calibrated geometric affinity G (docs/METHOD.md §4), and the
//! evaluation protocol of docs/METHOD.md §2.1 (per-frame TP/FP/FN, micro P/R/F1).

mod affinity;
pub mod appearance;
mod assignment;
pub mod bayes;
pub mod counts;
pub mod detection;
pub mod eval;
pub mod geometric;
pub mod global_eval;
pub mod global_tracking;
pub mod ground;
pub mod multiview;
pub mod refine;
pub mod report;
pub mod tracklets;

pub use affinity::AffinityMatrix;
pub use assignment::{assign, assign_with_unmatched, hungarian_max, Assignment, AssignError};
