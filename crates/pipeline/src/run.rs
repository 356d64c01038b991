//! One call that takes a dataset, pairs and frames to prepared pairs:
//! homographies and masks per pair, annotations per frame, cached matching
//! (when a matcher is given), box masses, tracklets and ground distances.

use crate::matching::{match_all, MatchStats, MatchingOptions};
use crate::method::{GroundSettings, PreparedPair};
use crate::pair::PairGeometry;
use anyhow::{bail, Result};
use indicatif::ProgressBar;
use mvassoc_assoc::detection::{label_frame, persons_in_both};
use mvassoc_assoc::eval::Counts;
use mvassoc_datasets::{CameraIndex, Dataset, Detections, FrameAnnotations, FrameId};
use mvassoc_geometry::{ImageSize, PixelBox};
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
    /// Detector boxes to associate instead of the annotations' boxes (which
    /// then only score them, docs/METHOD.md §5.2).
    pub detections: Option<&'a Detections>,
}

/// Everything the evaluation of any configuration needs.
pub struct Prepared {
    pub geometries: Vec<PairGeometry>,
    pub pairs: Vec<PreparedPair>,
    /// The boxes that were associated, per frame: the annotations, or the
    /// detections labelled with the personID they were matched to.
    pub annotations: Vec<FrameAnnotations>,
    /// The ground truth per frame when detections were associated.
    pub ground_truth: Option<Vec<FrameAnnotations>>,
    /// With detections: the detector's counts per camera (0-based), pooled
    /// over the frames.
    pub detector: Option<Vec<Counts>>,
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
    let truth = spec.frames.par_iter().map(|&f| ds.annotations(f)).collect::<Result<Vec<_>, _>>()?;
    let (annotations, ground_truth, detector) = match spec.detections {
        None => (truth, None, None),
        Some(dets) => {
            let n = ds.num_cameras();
            let mut pooled = vec![Counts::default(); n];
            let labelled: Vec<FrameAnnotations> = truth
                .iter()
                .map(|gt| {
                    let boxes: Vec<Vec<PixelBox>> =
                        (0..n).map(|c| dets.in_frame(CameraIndex(c), gt.frame).iter().map(|d| d.bbox).collect()).collect();
                    let (lab, counts) = label_frame(gt, &boxes);
                    for (p, c) in pooled.iter_mut().zip(counts) {
                        p.add(c);
                    }
                    lab
                })
                .collect();
            (labelled, Some(truth), Some(pooled))
        }
    };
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
        .map(|(k, g)| {
            let mut p = PreparedPair::new(&ds.description, g, &annotations, corrs.as_ref().map(|c| c[k].as_slice()), &spec.ground)?;
            if let Some(gt) = &ground_truth {
                p.end_to_end_positives = Some(gt.iter().map(|f| persons_in_both(f, g.a, g.b)).collect());
            }
            Ok(p)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Prepared { geometries, pairs, annotations, ground_truth, detector, stats })
}
