//! One call that takes a dataset, pairs and frames to prepared pairs:
//! homographies and masks per pair, annotations per frame, cached matching
//! (when a matcher is given), box masses, tracklets and ground distances.

use crate::matching::{match_all, MatchStats, MatchingOptions};
use crate::method::{GroundSettings, PreparedPair};
use crate::pair::PairGeometry;
use anyhow::{bail, Result};
use indicatif::ProgressBar;
use mvassoc_assoc::detection::{label_frame, persons_in_both};
use mvassoc_assoc::counts::Counts;
use mvassoc_datasets::{CameraIndex, Dataset, Detection, Detections, FrameAnnotations, FrameId};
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
    /// With simulated detections: the same boxes with the simulated person's
    /// id (`Detections::read_simulated_sources`), to score what a correct
    /// association of them gets.
    pub detection_sources: Option<&'a Detections>,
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
    /// With detections: per frame and camera (0-based), each box's confidence,
    /// in the order of that camera's boxes in `annotations`.
    pub confidences: Option<Vec<Vec<Vec<f64>>>>,
    /// With simulated detections that give their sources: per frame and
    /// camera, each box's simulated personID (-1: a false alarm), in the same
    /// order.
    pub sources: Option<Vec<Vec<Vec<i64>>>>,
    pub stats: MatchStats,
    /// Each box's colours, per frame, camera (0-based) and box of
    /// `annotations` ([`crate::appearance::run_colours`]): the tracker's
    /// appearance cue; `None` when not read (no images, or turned off).
    pub colours: Option<Vec<crate::appearance::FrameColours>>,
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
    let n = ds.num_cameras();
    let counts: Vec<Vec<usize>> = truth.iter().map(|a| view_counts(a, n)).collect();
    check_boxes_per_view(&spec.pairs, &counts, |t| ds.annotation_path(truth[t].frame).display().to_string())?;
    if let Some(dets) = spec.detections {
        let counts: Vec<Vec<usize>> =
            truth.iter().map(|gt| (0..n).map(|c| dets.in_frame(CameraIndex(c), gt.frame).len()).collect()).collect();
        check_boxes_per_view(&spec.pairs, &counts, |t| format!("--boxes: the detections of frame {}", truth[t].frame))?;
    }
    // Per frame and camera, one value of each detection, in the boxes' order.
    fn per_box<T>(truth: &[FrameAnnotations], n: usize, dets: &Detections, value: fn(&Detection) -> T) -> Vec<Vec<Vec<T>>> {
        truth.iter().map(|gt| (0..n).map(|c| dets.in_frame(CameraIndex(c), gt.frame).iter().map(value).collect()).collect()).collect()
    }
    let confidences = spec.detections.map(|dets| per_box(&truth, n, dets, |d| d.confidence));
    let sources = spec.detections.and(spec.detection_sources).map(|src| per_box(&truth, n, src, |d| d.track_id));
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
    check_box_pairs(&spec.pairs, &annotations.iter().map(|a| view_counts(a, n)).collect::<Vec<_>>(), ds)?;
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
    Ok(Prepared { geometries, pairs, annotations, ground_truth, detector, confidences, sources, stats, colours: None })
}

/// At most this many boxes in one view of one frame (of the views a run
/// associates; issue 15.4). The assignment of a frame is cubic in its boxes and
/// refinement scores every box pair: at this limit one frame of one pair takes
/// about 4.5 s with refinement (2,000 boxes: 30 s; 5,000: many minutes; the
/// figures are in BENCHMARKS.md, "Reliability"). More is refused, naming the file.
pub const MAX_BOXES_PER_VIEW: usize = 1_000;

/// At most this many box pairs (a box of view a with one of view b in the same
/// frame), summed over a run's frames and camera pairs: each is kept as a ground
/// distance (8 bytes) until the run ends, so this bounds that memory at 0.8 GB.
/// A WILDTRACK-sized run (400 frames, the 8 paper pairs, 20-40 people a view) holds 1-5 million.
pub const MAX_BOX_PAIRS: u64 = 100_000_000;

/// Boxes per camera (0-based) in one frame.
fn view_counts(ann: &FrameAnnotations, num_cameras: usize) -> Vec<usize> {
    let mut n = vec![0; num_cameras];
    for p in &ann.persons {
        for (c, b) in p.boxes.iter().enumerate() {
            if b.is_some() && c < num_cameras {
                n[c] += 1;
            }
        }
    }
    n
}

/// Refuses a frame with more than [`MAX_BOXES_PER_VIEW`] boxes in a view of
/// `pairs`; `counts[t][c]`: boxes of camera `c` in frame `t`, `source(t)` names
/// where frame `t`'s boxes come from.
fn check_boxes_per_view(pairs: &[(CameraIndex, CameraIndex)], counts: &[Vec<usize>], source: impl Fn(usize) -> String) -> Result<()> {
    for (t, row) in counts.iter().enumerate() {
        for c in pairs.iter().flat_map(|&(a, b)| [a, b]) {
            let k = row.get(c.0).copied().unwrap_or(0);
            if k > MAX_BOXES_PER_VIEW {
                bail!(
                    "{}: {k} boxes in view C{}, more than the {MAX_BOXES_PER_VIEW} per view and frame that association takes (its assignment is cubic in the boxes)",
                    source(t),
                    c.0 + 1
                );
            }
        }
    }
    Ok(())
}

/// Refuses a run of more than [`MAX_BOX_PAIRS`] box pairs.
fn check_box_pairs(pairs: &[(CameraIndex, CameraIndex)], counts: &[Vec<usize>], ds: &Dataset) -> Result<()> {
    let at = |row: &[usize], c: CameraIndex| row.get(c.0).copied().unwrap_or(0) as u64;
    let total: u64 = counts.iter().map(|row| pairs.iter().map(|&(a, b)| at(row, a) * at(row, b)).sum::<u64>()).sum();
    if total > MAX_BOX_PAIRS {
        bail!(
            "{}: {total} box pairs (a box of one view with a box of the other, in one frame) over {} frames and {} camera pairs, more than the {MAX_BOX_PAIRS} a run holds in memory; choose fewer frames (--frames) or pairs (--pairs)",
            ds.root.join("annotations_positions").display(),
            counts.len(),
            pairs.len()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_limits_refuse_beyond_and_accept_at_the_limit() {
        let pairs = [(CameraIndex(0), CameraIndex(3))];
        let name = |t: usize| format!("frame{t}.json");
        let mut row = vec![0; 7];
        row[0] = MAX_BOXES_PER_VIEW;
        row[3] = MAX_BOXES_PER_VIEW;
        // A view outside the run's pairs may hold any number.
        row[1] = 50 * MAX_BOXES_PER_VIEW;
        check_boxes_per_view(&pairs, &[row.clone()], name).unwrap();
        row[3] += 1;
        let e = check_boxes_per_view(&pairs, &[vec![0; 7], row], name).unwrap_err().to_string();
        assert!(e.starts_with("frame1.json: 1001 boxes in view C4, more than the 1000"), "{e}");
        assert!(!e.contains('\n'));

        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-mini");
        let ds = Dataset::open(&root, None).unwrap();
        let full = vec![MAX_BOXES_PER_VIEW; 7];
        let frames = (MAX_BOX_PAIRS / (MAX_BOXES_PER_VIEW * MAX_BOXES_PER_VIEW) as u64) as usize;
        check_box_pairs(&pairs, &vec![full.clone(); frames], &ds).unwrap();
        let e = check_box_pairs(&pairs, &vec![full; frames + 1], &ds).unwrap_err().to_string();
        assert!(e.contains("annotations_positions: 101000000 box pairs") && e.contains("over 101 frames and 1 camera pairs"), "{e}");
        assert!(!e.contains('\n'));
    }
}
