//! Honest scoring with detector boxes (docs/METHOD.md §5.2): per view and
//! frame the detections are matched one-to-one to the ground-truth boxes by
//! the Hungarian method on IoU, keeping matches with IoU ≥ 0.5; a matched
//! detection carries the ground-truth personID, an unmatched one is
//! background (an id no other box has, so it is never part of a true pair).
//! Association then runs on the detections; a predicted pair is a TP when
//! both detections carry the same personID. The end-to-end false negatives
//! count every person with a ground-truth box in both views that is not a TP
//! pair; the association-only ones only those detected in both views.

use crate::counts::{Counts, Scores};
use crate::{assign_with_unmatched, AffinityMatrix};
use mvassoc_datasets::{CameraIndex, FrameAnnotations, Person};
use mvassoc_geometry::PixelBox;
use serde::Serialize;

/// The IoU a detection needs with a ground-truth box to be that person.
pub const MIN_IOU: f64 = 0.5;

/// For each detection, the ground-truth box it is matched to (maximum total
/// IoU over one-to-one matches with IoU ≥ `min_iou`), or `None`.
pub fn match_to_ground_truth(gt: &[PixelBox], dets: &[PixelBox], min_iou: f64) -> Vec<Option<usize>> {
    // Scores below the threshold are never worth taking: with the unmatched
    // option at 0 the assignment maximises the total IoU of the kept matches.
    let s = AffinityMatrix::from_fn(dets.len(), gt.len(), |d, g| {
        let iou = dets[d].iou(&gt[g]);
        if iou >= min_iou {
            iou
        } else {
            -1.0
        }
    });
    let mut out = vec![None; dets.len()];
    for a in assign_with_unmatched(&s, &vec![0.0; dets.len()], &vec![0.0; gt.len()]).expect("IoU is finite") {
        out[a.i] = Some(a.j);
    }
    out
}

/// How a detector did in one view over a run's frames: detections matched
/// to a person (tp), unmatched detections (fp), people it missed (fn).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DetectionScores {
    /// 1-based camera number.
    pub camera: usize,
    /// Counts and the precision, recall and F1 from them.
    #[serde(flatten)]
    pub scores: Scores,
}

impl DetectionScores {
    /// Scores of a camera from its counts pooled over `frames` frames.
    pub fn new(camera: CameraIndex, frames: usize, c: Counts) -> Self {
        Self { camera: camera.one_based(), scores: Scores::of(frames, c) }
    }
}

/// The id of the `k`-th background detection of camera `c`: negative and
/// unique per (camera, detection), so two of them never make a true pair.
fn background_id(c: usize, k: usize) -> i64 {
    -1 - (c as i64) * 1_000_000 - k as i64
}

/// One frame's detections as annotations (one person per detection, with a
/// box in its own camera only, carrying the matched personID or a background
/// id), and the detector's counts per camera for that frame.
pub fn label_frame(gt: &FrameAnnotations, detections: &[Vec<PixelBox>]) -> (FrameAnnotations, Vec<Counts>) {
    let n = detections.len();
    let mut persons = Vec::new();
    let mut counts = Vec::with_capacity(n);
    for (c, dets) in detections.iter().enumerate() {
        let truth = gt.boxes_in(CameraIndex(c));
        let boxes: Vec<PixelBox> = truth.iter().map(|(_, b)| *b).collect();
        let matched = match_to_ground_truth(&boxes, dets, MIN_IOU);
        let tp = matched.iter().filter(|m| m.is_some()).count() as u64;
        counts.push(Counts { tp, fp: dets.len() as u64 - tp, fn_: boxes.len() as u64 - tp });
        for (k, (d, m)) in dets.iter().zip(&matched).enumerate() {
            let mut views = vec![None; n];
            views[c] = Some(*d);
            let (person_id, position_id) = match m {
                Some(g) => {
                    let p = &gt.persons[truth[*g].0];
                    (p.person_id, p.position_id)
                }
                None => (background_id(c, k), -1),
            };
            persons.push(Person { person_id, position_id, boxes: views });
        }
    }
    (FrameAnnotations { frame: gt.frame, persons }, counts)
}

/// Persons with a ground-truth box in both views: the end-to-end positives.
pub fn persons_in_both(gt: &FrameAnnotations, a: CameraIndex, b: CameraIndex) -> u64 {
    gt.persons.iter().filter(|p| p.boxes.get(a.0).copied().flatten().is_some() && p.boxes.get(b.0).copied().flatten().is_some()).count()
        as u64
}

/// Box heights (pixels) that split a detector's recall and precision:
/// `[0, 40)`, `[40, 80)`, `[80, 160)`, `[160, 320)`, `[320, inf)`.
pub const HEIGHT_BINS: [f64; 4] = [40.0, 80.0, 160.0, 320.0];

/// A detector's counts by box height over frames and views (docs/METHOD.md
/// §11): recall by the annotated box's height (`found` of `truth`), precision
/// by the detection's (`matched` of `detections`), matched as §5.2 matches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct HeightBin {
    /// Lower edge, pixels.
    pub from_px: f64,
    /// Upper edge, pixels (infinite for the last).
    pub to_px: f64,
    /// Annotated boxes of this height.
    pub truth: u64,
    /// Of them, matched by a detection.
    pub found: u64,
    /// Detections of this height.
    pub detections: u64,
    /// Of them, matched to an annotated box.
    pub matched: u64,
}

impl HeightBin {
    /// `found / truth` (`None` without annotated boxes).
    pub fn recall(&self) -> Option<f64> {
        (self.truth > 0).then(|| self.found as f64 / self.truth as f64)
    }

    /// `matched / detections` (`None` without detections).
    pub fn precision(&self) -> Option<f64> {
        (self.detections > 0).then(|| self.matched as f64 / self.detections as f64)
    }
}

/// Counts by [`HEIGHT_BINS`] of one view's frames: `(truth, detections)` per frame.
pub fn by_height<'a>(frames: impl IntoIterator<Item = (&'a [PixelBox], &'a [PixelBox])>) -> Vec<HeightBin> {
    let edges: Vec<f64> = std::iter::once(0.0).chain(HEIGHT_BINS).chain(std::iter::once(f64::INFINITY)).collect();
    let mut bins: Vec<HeightBin> = edges.windows(2).map(|w| HeightBin { from_px: w[0], to_px: w[1], ..Default::default() }).collect();
    let bin = |b: &PixelBox| HEIGHT_BINS.iter().take_while(|&&e| b.height() >= e).count();
    for (truth, dets) in frames {
        let matched = match_to_ground_truth(truth, dets, MIN_IOU);
        let mut found = vec![false; truth.len()];
        for (d, m) in dets.iter().zip(&matched) {
            let k = bin(d);
            bins[k].detections += 1;
            if let Some(g) = m {
                bins[k].matched += 1;
                found[*g] = true;
            }
        }
        for (t, f) in truth.iter().zip(found) {
            let k = bin(t);
            bins[k].truth += 1;
            bins[k].found += u64::from(f);
        }
    }
    bins
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::PairFrame;
    use mvassoc_datasets::FrameId;
    use rand::{Rng, SeedableRng};

    fn bx(x: f64, y: f64, w: f64, h: f64) -> PixelBox {
        PixelBox { xmin: x, ymin: y, xmax: x + w, ymax: y + h }
    }

    /// Best total IoU over one-to-one matches with IoU >= min, by enumeration.
    fn brute(gt: &[PixelBox], dets: &[PixelBox], min: f64) -> f64 {
        fn rec(gt: &[PixelBox], dets: &[PixelBox], min: f64, d: usize, used: &mut Vec<bool>) -> f64 {
            if d == dets.len() {
                return 0.0;
            }
            let mut best = rec(gt, dets, min, d + 1, used);
            for g in 0..gt.len() {
                let iou = dets[d].iou(&gt[g]);
                if !used[g] && iou >= min {
                    used[g] = true;
                    best = best.max(iou + rec(gt, dets, min, d + 1, used));
                    used[g] = false;
                }
            }
            best
        }
        rec(gt, dets, min, 0, &mut vec![false; gt.len()])
    }

    #[test]
    fn iou_matching_equals_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for trial in 0..800 {
            let ng = rng.random_range(0..6);
            let nd = rng.random_range(0..6);
            let gt: Vec<PixelBox> = (0..ng).map(|_| bx(rng.random_range(0.0..60.0), 0.0, 20.0, 40.0)).collect();
            let dets: Vec<PixelBox> =
                (0..nd).map(|_| bx(rng.random_range(0.0..60.0), rng.random_range(-5.0..5.0), rng.random_range(12.0..28.0), 40.0)).collect();
            let m = match_to_ground_truth(&gt, &dets, MIN_IOU);
            let mut used: Vec<usize> = m.iter().flatten().copied().collect();
            let total: f64 = m.iter().enumerate().filter_map(|(d, g)| g.map(|g| dets[d].iou(&gt[g]))).sum();
            assert!(m.iter().enumerate().all(|(d, g)| g.is_none_or(|g| dets[d].iou(&gt[g]) >= MIN_IOU)));
            let n = used.len();
            used.sort_unstable();
            used.dedup();
            assert_eq!(used.len(), n, "one-to-one");
            assert!((total - brute(&gt, &dets, MIN_IOU)).abs() < 1e-9, "trial {trial}");
        }
    }

    #[test]
    fn scores_a_hand_made_two_camera_frame() {
        // Ground truth: persons 1, 2, 3 in both views; person 4 in view a only.
        let p = |id: i64, a: Option<PixelBox>, b: Option<PixelBox>| Person { person_id: id, position_id: 0, boxes: vec![a, b] };
        let gt = FrameAnnotations {
            frame: FrameId(0),
            persons: vec![
                p(1, Some(bx(0.0, 0.0, 20.0, 40.0)), Some(bx(100.0, 0.0, 20.0, 40.0))),
                p(2, Some(bx(50.0, 0.0, 20.0, 40.0)), Some(bx(150.0, 0.0, 20.0, 40.0))),
                p(3, Some(bx(200.0, 0.0, 20.0, 40.0)), Some(bx(300.0, 0.0, 20.0, 40.0))),
                p(4, Some(bx(400.0, 0.0, 20.0, 40.0)), None),
            ],
        };
        // View a: 1 exact, 2 cut in half by an occluder (IoU 0.5: kept),
        // person 3 missed, 4 found, plus a false alarm.
        // View b: 1 slightly loose (IoU > 0.5), 2 found, 3 cut too much (IoU 0.25: background).
        let det_a = vec![bx(0.0, 0.0, 20.0, 40.0), bx(50.0, 0.0, 20.0, 20.0), bx(400.0, 0.0, 20.0, 40.0), bx(600.0, 0.0, 20.0, 40.0)];
        let det_b = vec![bx(99.0, -1.0, 22.0, 42.0), bx(150.0, 0.0, 20.0, 40.0), bx(300.0, 0.0, 20.0, 10.0)];
        let (lab, counts) = label_frame(&gt, &[det_a, det_b]);
        assert_eq!(counts[0], Counts { tp: 3, fp: 1, fn_: 1 }, "view a: 1, 2, 4 found; false alarm; 3 missed");
        assert_eq!(counts[1], Counts { tp: 2, fp: 1, fn_: 1 }, "view b: 1, 2 found; cut box of 3 is background");
        let pf = PairFrame::new(&lab, CameraIndex(0), CameraIndex(1));
        assert_eq!(pf.ids_a[..3], [1, 2, 4]);
        assert!(pf.ids_a[3] < 0 && pf.ids_b[2] < 0 && pf.ids_a[3] != pf.ids_b[2]);
        // A method pairs 1-1 (right), 2-2 (right), and the false alarm with 3's cut box (wrong).
        let pairs = [(0, 0), (1, 1), (3, 2)];
        let assoc = pf.score(&pairs);
        assert_eq!(assoc, Counts { tp: 2, fp: 1, fn_: 0 }, "association-only: persons 1 and 2 were detected in both");
        let e2e_positives = persons_in_both(&gt, CameraIndex(0), CameraIndex(1));
        assert_eq!(e2e_positives, 3);
        assert_eq!(Counts { fn_: e2e_positives - assoc.tp, ..assoc }, Counts { tp: 2, fp: 1, fn_: 1 }, "end to end: person 3 missed");
    }

    #[test]
    fn by_height_counts_each_box_in_its_bin() {
        // Truth: a 30-px person found, a 100-px person missed, a 400-px person
        // found; detections: the two matches and a 50-px false alarm.
        let truth = [bx(0.0, 0.0, 10.0, 30.0), bx(100.0, 0.0, 40.0, 100.0), bx(300.0, 0.0, 150.0, 400.0)];
        let dets = [bx(0.5, 0.0, 10.0, 30.0), bx(900.0, 0.0, 20.0, 50.0), bx(302.0, 3.0, 150.0, 398.0)];
        let bins = by_height([(&truth[..], &dets[..]), (&truth[..1], &[][..])]);
        let got: Vec<(u64, u64, u64, u64)> = bins.iter().map(|b| (b.truth, b.found, b.detections, b.matched)).collect();
        assert_eq!(got, vec![(2, 1, 1, 1), (0, 0, 1, 0), (1, 0, 0, 0), (0, 0, 0, 0), (1, 1, 1, 1)]);
        assert_eq!(bins[0].recall(), Some(0.5));
        assert_eq!(bins[1].precision(), Some(0.0));
        assert_eq!(bins[3].recall(), None);
        assert_eq!((bins[4].from_px, bins[4].to_px), (320.0, f64::INFINITY));
    }
}
