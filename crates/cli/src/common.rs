//! Arguments shared by several subcommands, and their conversions from the
//! CLI's 1-based camera numbers to the library's 0-based indices.

use anyhow::{bail, Context, Result};
use mvassoc_datasets::{CameraIndex, Dataset, DatasetKind};
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct DatasetArgs {
    /// Dataset folder in the WILDTRACK layout (calibrations/,
    /// annotations_positions/, optionally Image_subsets/).
    #[arg(long, value_name = "DIR")]
    pub dataset: PathBuf,
    /// Dataset family; detected from the calibration file names when omitted.
    #[arg(long, value_name = "KIND", value_parser = parse_kind)]
    pub dataset_kind: Option<DatasetKind>,
    /// Calibration to use instead of the dataset's: a cameras.json file (per
    /// camera K, distortion, rvec or R, t, image size; the unit; see
    /// docs/METHOD.md §7.2.1), or a folder of intrinsic files in WILDTRACK's
    /// layout such as DIR/calibrations/intrinsic_original (lens distortion;
    /// the images are then the original, distorted ones). Default: the
    /// dataset's calibrations/intrinsic_zero (else intrinsic_original) and
    /// calibrations/extrinsic.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
}

pub fn parse_kind(s: &str) -> Result<DatasetKind, String> {
    s.parse()
}

impl DatasetArgs {
    pub fn open(&self) -> Result<Dataset> {
        if let Some(c) = &self.calibration {
            if !c.exists() {
                bail!("{}: --calibration file not found", c.display());
            }
        }
        Ok(Dataset::open_with(&self.dataset, self.dataset_kind, self.calibration.as_deref())?)
    }
}

/// A camera pair as the user writes it: `1,4` or `1-4` (1-based).
pub fn parse_pair(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once([',', '-'])
        .ok_or_else(|| format!("pair '{s}' is not of the form A,B (e.g. 1,4)"))?;
    let n = |v: &str| v.trim().parse::<usize>().map_err(|_| format!("pair '{s}': '{v}' is not a camera number"));
    let (a, b) = (n(a)?, n(b)?);
    if a == b {
        return Err(format!("pair '{s}' names the same camera twice"));
    }
    Ok((a, b))
}

/// `--pairs`: `paper` (the paper's eight), `all` (every pair), or a list
/// `1-4,1-6,...`.
pub fn parse_pairs(s: &str, num_cameras: usize) -> Result<Vec<(CameraIndex, CameraIndex)>> {
    let raw: Vec<(usize, usize)> = match s.trim() {
        "paper" => mvassoc_assoc::report::paper_pairs().into_iter().map(|p| (p[0], p[1])).collect(),
        "all" => (1..=num_cameras).flat_map(|a| (a + 1..=num_cameras).map(move |b| (a, b))).collect(),
        list => list
            .split(',')
            .map(|p| parse_pair(&p.replace(':', "-")).map_err(anyhow::Error::msg))
            .collect::<Result<_>>()
            .with_context(|| format!("--pairs '{s}' (use 'paper', 'all' or e.g. 1-4,1-6)"))?,
    };
    if raw.is_empty() {
        bail!("--pairs '{s}' names no pair");
    }
    raw.into_iter().map(|(a, b)| Ok((camera(a, num_cameras)?, camera(b, num_cameras)?))).collect()
}

/// A 1-based camera number checked against the dataset.
pub fn camera(n: usize, num_cameras: usize) -> Result<CameraIndex> {
    match CameraIndex::from_one_based(n) {
        Some(c) if c.0 < num_cameras => Ok(c),
        _ => bail!("camera {n} does not exist: this dataset has cameras 1..{num_cameras}"),
    }
}

/// Writes text to a file atomically, creating its folder.
pub fn write_output(path: &std::path::Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent() {
        mvassoc_datasets::io::create_dir_all(dir)?;
    }
    mvassoc_datasets::io::write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// The frames of `--frames SPEC` (`A-B`, `0,5,10`, `first:N`), or all of the dataset's.
pub fn selected_frames(ds: &mvassoc_datasets::Dataset, spec: Option<&str>) -> anyhow::Result<Vec<mvassoc_datasets::FrameId>> {
    match spec {
        Some(spec) => ds.select_frames(spec).map_err(anyhow::Error::msg),
        None => Ok(ds.frames.clone()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_pairs() {
        assert_eq!(parse_pair("1,4"), Ok((1, 4)));
        assert_eq!(parse_pair("5-7"), Ok((5, 7)));
        assert!(parse_pair("3,3").is_err());
        assert!(parse_pair("x").is_err());
        let p = parse_pairs("paper", 7).unwrap();
        assert_eq!(p.len(), 8);
        assert_eq!(p[0], (CameraIndex(0), CameraIndex(3)));
        assert_eq!(parse_pairs("all", 7).unwrap().len(), 21);
        assert_eq!(parse_pairs("1-4,2-3", 7).unwrap()[1], (CameraIndex(1), CameraIndex(2)));
        assert!(parse_pairs("1-9", 7).unwrap_err().to_string().contains("camera 9 does not exist"));
    }
}
