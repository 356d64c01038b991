//! One call that takes a dataset, pairs and frames to prepared pairs:
//! homographies and masks per pair, annotations per frame, cached matching
//! (when a matcher is given), box masses, tracklets and ground distances.

use crate::matching::{match_all, MatchStats, MatchingOptions};
use crate::method::{GroundSettings, PreparedPair};
use crate::pair::PairGeometry;
use anyhow::{bail, Result};
use indicatif::ProgressBar;
use mvassoc_datasets::{CameraIndex, Dataset, FrameAnnotations, FrameId};
use mvassoc_geometry::ImageSize;
use mvassoc_correspondence::Matcher;
use rayon::prelude::*;

/// What a run is over.
pub struct RunSpec<'a> {
    pub dataset: &'a Dataset,
    pub pairs: Vec<(CameraIndex, CameraIndex)>,
    pub frames: Vec<FrameId>,
    pub size: ImageSize,
    pub plane_height_cm: f64,
    /// `None`: only the geometric method can be evaluated.
    pub matcher: Option<&'a dyn Matcher>,
    pub matching: MatchingOptions,
    /// The robust ground model and whether each pair's geometry is refined.
    pub ground: GroundSettings,
}

/// Everything the evaluation of any configuration needs.
pub struct Prepared {
    pub geometries: Vec<PairGeometry>,
    pub pairs: Vec<PreparedPair>,
    pub annotations: Vec<FrameAnnotations>,
    pub stats: MatchStats,
}

pub fn prepare(spec: &RunSpec, progress: &ProgressBar) -> Result<Prepared> {
    let ds = spec.dataset;
    if spec.matcher.is_some() && !ds.has_images {
        bail!(
            "{}: no Image_subsets folder; methods that match images (M4, M5, fused) need the frames (the geometric method does not)",
            ds.root.display()
        );
    }
    let geometries = spec
        .pairs
        .par_iter()
        .map(|&(a, b)| PairGeometry::new(ds, a, b, spec.size, spec.plane_height_cm))
        .collect::<Result<Vec<_>>>()?;
    let annotations = spec.frames.par_iter().map(|&f| ds.annotations(f)).collect::<Result<Vec<_>, _>>()?;
    let (corrs, stats) = match spec.matcher {
        Some(m) => {
            progress.set_length((geometries.len() * spec.frames.len()) as u64);
            let (c, s) = match_all(ds, &geometries, &spec.frames, Some(&annotations), m, &spec.matching, progress)?;
            (Some(c), s)
        }
        None => (None, MatchStats::default()),
    };
    progress.finish_and_clear();
    let pairs = geometries
        .par_iter()
        .enumerate()
        .map(|(k, g)| PreparedPair::new(&ds.description, g, &annotations, corrs.as_ref().map(|c| c[k].as_slice()), &spec.ground))
        .collect::<Result<Vec<_>>>()?;
    Ok(Prepared { geometries, pairs, annotations, stats })
}
