//! `run.json`: what an `associate` run was run on, written beside its
//! identities so `mvassoc view --run DIR` finds the dataset without being
//! told again.
//!
//! ```json
//! {"tool": "mvassoc associate", "version": "0.1.0", "dataset": "/data/wildtrack",
//!  "calibration": null, "boxes": null, "method": "fused", "cameras": [1, 2, 3]}
//! ```

use mvassoc_datasets::io::{read_text, write_atomic};
use mvassoc_datasets::DatasetError;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The file name of the record in a run folder.
pub const RUN_RECORD_FILE: &str = "run.json";

/// The inputs of a run, as absolute paths where the run could make them so.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunRecord {
    /// The program that wrote the run (`mvassoc associate`, `mvassoc demo`).
    pub tool: String,
    /// Its version.
    pub version: String,
    /// The dataset folder.
    pub dataset: PathBuf,
    /// A calibration given apart from the dataset (`--calibration`), if any.
    #[serde(default)]
    pub calibration: Option<PathBuf>,
    /// The boxes' folder (`--boxes`), `None` for the dataset's annotations.
    #[serde(default)]
    pub boxes: Option<PathBuf>,
    /// The association method.
    pub method: String,
    /// The 1-based cameras associated.
    pub cameras: Vec<usize>,
}

impl RunRecord {
    /// Writes `dir/run.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<(), DatasetError> {
        let path = dir.join(RUN_RECORD_FILE);
        let text = serde_json::to_string_pretty(self).map_err(|e| DatasetError::new(&path, e.to_string()))?;
        mvassoc_datasets::io::create_dir_all(dir)?;
        write_atomic(&path, text.as_bytes())
    }

    /// Reads `dir/run.json`: `Ok(None)` when the folder has none (a run of
    /// an earlier version), an error naming the file when it is not a record.
    pub fn read(dir: &Path) -> Result<Option<Self>, DatasetError> {
        let path = dir.join(RUN_RECORD_FILE);
        if !path.exists() {
            return Ok(None);
        }
        let text = read_text(&path)?;
        serde_json::from_str(&text).map(Some).map_err(|e| DatasetError::new(&path, e.to_string()))
    }
}

/// `p` made absolute against the working directory (unchanged when it cannot be).
pub fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_names_a_bad_file() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(RunRecord::read(dir.path()).unwrap(), None);
        let r = RunRecord {
            tool: "mvassoc associate".into(),
            version: "0.1.0".into(),
            dataset: "/data/d".into(),
            calibration: None,
            boxes: Some("/data/d/detections".into()),
            method: "geometric".into(),
            cameras: vec![1, 3],
        };
        r.write(dir.path()).unwrap();
        assert_eq!(RunRecord::read(dir.path()).unwrap(), Some(r));
        std::fs::write(dir.path().join(RUN_RECORD_FILE), "{\"tool\": 3}").unwrap();
        let e = RunRecord::read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("run.json") && e.contains("line 1") && !e.contains('\n'), "{e}");
    }
}
