//! What a person looks at after a run: the interactive viewer of an
//! `mvassoc associate` run (`viewer.html`, static, works from `file://` and
//! offline), the demo's `index.html` (`index`: a summary first, a caption on
//! every table) and the record a run leaves of its inputs (`run.json`) so the
//! viewer can find the dataset's images, calibration and ground truth again.
//!
//! The data flow ends here: identities (and the dataset they came from) in,
//! files for a browser out. Nothing here needs the neural stack.

pub mod html;
pub mod index;
pub mod run_record;
pub mod viewer;

pub use run_record::RunRecord;
pub use viewer::{build_viewer, viewer_data, ViewerData, ViewerOptions, ViewerSummary};
