//! Metrics of all-camera association (docs/METHOD.md §9.3): pooled pairwise
//! precision/recall/F1 over every overlapping camera pair and frame, IPAA-X,
//! cycle-inconsistent camera triplets, and over time IDF1 and ID switches of
//! the global identities per camera.
//!
//! IPAA follows MessyTable (Cai et al., ECCV 2020, §5.1) as Self-MVA's
//! evaluation uses it; IDF1 follows Ristani et al. (ECCV 2016 workshops) and
//! the ID switches the CLEAR MOT accounting, both as py-motmetrics 1.4
//! (`motmetrics/mot.py`, `MOTAccumulator.update`; `metrics.py`,
//! `id_global_assignment`) computes them from IoU distances with a 0.5
//! threshold.

use crate::detection::MIN_IOU;
use crate::counts::Counts;
use crate::{assign_with_unmatched, hungarian_max, AffinityMatrix};
use mvassoc_geometry::PixelBox;
use serde::Serialize;
use std::collections::{HashMap, HashSet};

/// The predicted pairs between two views of one frame, from global ids: box
/// `i` of a and `j` of b pair when they carry the same id (ids are unique
/// within a view).
pub fn pairs_from_ids(ids_a: &[u64], ids_b: &[u64]) -> Vec<(usize, usize)> {
    pairs_of_equal_ids(ids_a, ids_b, |_| true)
}

/// [`pairs_from_ids`] over the ids that `pairs` accepts (the others, e.g.
/// the -1 of a false alarm, pair with nothing).
pub fn pairs_of_equal_ids<T: Copy + Eq + std::hash::Hash>(ids_a: &[T], ids_b: &[T], pairs: impl Fn(T) -> bool) -> Vec<(usize, usize)> {
    let in_b: HashMap<T, usize> = ids_b.iter().enumerate().filter(|&(_, &id)| pairs(id)).map(|(j, &id)| (id, j)).collect();
    ids_a.iter().enumerate().filter(|&(_, &id)| pairs(id)).filter_map(|(i, id)| in_b.get(id).map(|&j| (i, j))).collect()
}

/// One (frame, camera pair) sample's IPAA score: `truth_a`, `truth_b` the
/// ground-truth personID of each box (negative: background, not an identity),
/// `pairs` the predicted pairs. An identity in both views is right when its
/// two boxes are paired with each other; an identity in one view only is
/// right when its box is paired with nothing. Returns `right / |L1 ∪ L2|`,
/// `None` when neither view holds an identity.
pub fn ipaa_sample(truth_a: &[i64], truth_b: &[i64], pairs: &[(usize, usize)]) -> Option<f64> {
    let partner_a: HashMap<usize, usize> = pairs.iter().copied().collect();
    let partner_b: HashMap<usize, usize> = pairs.iter().map(|&(i, j)| (j, i)).collect();
    let box_a: HashMap<i64, usize> = truth_a.iter().enumerate().filter(|(_, &t)| t >= 0).map(|(i, &t)| (t, i)).collect();
    let box_b: HashMap<i64, usize> = truth_b.iter().enumerate().filter(|(_, &t)| t >= 0).map(|(j, &t)| (t, j)).collect();
    let union: HashSet<i64> = box_a.keys().chain(box_b.keys()).copied().collect();
    if union.is_empty() {
        return None;
    }
    let right = union
        .iter()
        .filter(|id| match (box_a.get(id), box_b.get(id)) {
            (Some(&i), Some(&j)) => partner_a.get(&i) == Some(&j),
            (Some(i), None) => !partner_a.contains_key(i),
            (None, Some(j)) => !partner_b.contains_key(j),
            (None, None) => unreachable!("in the union"),
        })
        .count();
    Some(right as f64 / union.len() as f64)
}

/// IPAA-100, -90 and -80: the share of samples scoring at least 100 %, 90 %
/// and 80 % (fractions in [0, 1]; 0 without samples).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Ipaa {
    /// Number of (frame, camera pair) samples with at least one identity.
    pub samples: usize,
    /// Share of samples with every identity right.
    pub ipaa_100: f64,
    /// Share with at least 90 % right.
    pub ipaa_90: f64,
    /// Share with at least 80 % right.
    pub ipaa_80: f64,
}

impl Ipaa {
    /// From the per-sample scores.
    pub fn of(scores: &[f64]) -> Self {
        let n = scores.len();
        // A small margin so 9/10 counts as 90 % despite rounding.
        let share = |x: f64| if n == 0 { 0.0 } else { scores.iter().filter(|&&s| s >= x - 1e-9).count() as f64 / n as f64 };
        Self { samples: n, ipaa_100: share(1.0), ipaa_90: share(0.9), ipaa_80: share(0.8) }
    }
}

/// IDF1 and ID switches of one camera's global identities over a run's frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct IdentityScores {
    /// 1-based camera number.
    pub camera: usize,
    /// Ground-truth boxes over the frames.
    pub gt_boxes: u64,
    /// Predicted boxes over the frames.
    pub predicted_boxes: u64,
    /// Identity true positives (boxes of the matched id pairs within IoU 0.5).
    pub idtp: u64,
    /// Identity false positives: predicted boxes not counted as `idtp`.
    pub idfp: u64,
    /// Identity false negatives: ground-truth boxes not counted as `idtp`.
    pub idfn: u64,
    /// `2 idtp / (gt_boxes + predicted_boxes)`.
    pub idf1: f64,
    /// Identity precision `idtp / predicted_boxes`.
    pub idp: f64,
    /// Identity recall `idtp / gt_boxes`.
    pub idr: f64,
    /// CLEAR MOT ID switches: a ground-truth person matched to a different
    /// predicted id than at its previous match.
    pub id_switches: u64,
}

/// One frame of one camera for [`identity_scores`]: ground-truth boxes with
/// their personID, predicted boxes with their global id.
#[derive(Clone, Debug, Default)]
pub struct TrackFrame {
    /// Ground truth: (personID, box).
    pub truth: Vec<(i64, PixelBox)>,
    /// Prediction: (global id, box).
    pub predicted: Vec<(u64, PixelBox)>,
}

/// IDF1 and ID switches of one camera (1-based `camera`) over `frames`, as
/// py-motmetrics computes them with IoU distances (`1 − IoU`, pairs farther than
/// 0.5 cannot match).
pub fn identity_scores(camera: usize, frames: &[TrackFrame]) -> IdentityScores {
    let gt_boxes: u64 = frames.iter().map(|f| f.truth.len() as u64).sum();
    let predicted_boxes: u64 = frames.iter().map(|f| f.predicted.len() as u64).sum();
    // IDF1: co-occurrences within the IoU threshold of every (gt id, predicted id);
    // the one-to-one id matching maximising their total is the global
    // assignment minimising IDFP + IDFN.
    let mut gt_index: HashMap<i64, usize> = HashMap::new();
    let mut pr_index: HashMap<u64, usize> = HashMap::new();
    let mut together: HashMap<(usize, usize), u64> = HashMap::new();
    for f in frames {
        for (g, gb) in &f.truth {
            let gi = { let k = gt_index.len(); *gt_index.entry(*g).or_insert(k) };
            for (p, pb) in &f.predicted {
                let pi = { let k = pr_index.len(); *pr_index.entry(*p).or_insert(k) };
                if gb.iou(pb) >= MIN_IOU {
                    *together.entry((gi, pi)).or_insert(0) += 1;
                }
            }
        }
        for (p, _) in &f.predicted {
            let k = pr_index.len();
            pr_index.entry(*p).or_insert(k);
        }
    }
    let m = AffinityMatrix::from_fn(gt_index.len(), pr_index.len(), |g, p| together.get(&(g, p)).copied().unwrap_or(0) as f64);
    let idtp: u64 = assign_with_unmatched(&m, &vec![0.0; m.rows()], &vec![0.0; m.cols()])
        .expect("counts are finite")
        .iter()
        .map(|a| a.affinity as u64)
        .sum();
    let ratio = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    IdentityScores {
        camera,
        gt_boxes,
        predicted_boxes,
        idtp,
        idfp: predicted_boxes - idtp,
        idfn: gt_boxes - idtp,
        idf1: ratio(2 * idtp, gt_boxes + predicted_boxes),
        idp: ratio(idtp, predicted_boxes),
        idr: ratio(idtp, gt_boxes),
        id_switches: id_switches(frames),
    }
}

/// CLEAR MOT ID switches as `MOTAccumulator.update` counts them: per frame,
/// a ground-truth person keeps its previous predicted id when that id is
/// present and within the IoU threshold; the others are matched by the
/// Hungarian method on IoU distance; a match to an id other than the
/// person's last match is a switch.
fn id_switches(frames: &[TrackFrame]) -> u64 {
    let mut last: HashMap<i64, u64> = HashMap::new();
    let mut switches = 0;
    for f in frames {
        let mut gt_used = vec![false; f.truth.len()];
        let mut pr_used = vec![false; f.predicted.len()];
        for (gi, (g, gb)) in f.truth.iter().enumerate() {
            let Some(&h) = last.get(g) else { continue };
            if let Some(pi) = f.predicted.iter().position(|(p, pb)| *p == h && gb.iou(pb) >= MIN_IOU) {
                if !pr_used[pi] {
                    gt_used[gi] = true;
                    pr_used[pi] = true;
                }
            }
        }
        let gts: Vec<usize> = (0..f.truth.len()).filter(|&i| !gt_used[i]).collect();
        let prs: Vec<usize> = (0..f.predicted.len()).filter(|&i| !pr_used[i]).collect();
        // Minimum total distance over the pairs within the threshold: maximise
        // (1 + IoU) on them, with a large negative elsewhere, and drop the
        // pairs beyond the threshold afterwards.
        let m = AffinityMatrix::from_fn(gts.len(), prs.len(), |a, b| {
            let iou = f.truth[gts[a]].1.iou(&f.predicted[prs[b]].1);
            if iou >= MIN_IOU {
                1.0 + iou
            } else {
                -1e6
            }
        });
        for (a, b) in hungarian_max(&m).expect("finite") {
            if m.get(a, b) < 0.0 {
                continue;
            }
            let (g, h) = (f.truth[gts[a]].0, f.predicted[prs[b]].0);
            if last.get(&g).is_some_and(|&l| l != h) {
                switches += 1;
            }
            last.insert(g, h);
        }
    }
    switches
}

/// Pooled pairwise counts of one sample: box ids of both views, predicted
/// pairs, and optionally the end-to-end positives (persons with a
/// ground-truth box in both views, detected or not).
pub fn pair_counts(truth_a: &[i64], truth_b: &[i64], pairs: &[(usize, usize)]) -> Counts {
    let tp = pairs.iter().filter(|&&(i, j)| truth_a[i] >= 0 && truth_a[i] == truth_b[j]).count() as u64;
    let in_b: HashSet<i64> = truth_b.iter().copied().filter(|&t| t >= 0).collect();
    let positives = truth_a.iter().filter(|t| **t >= 0 && in_b.contains(t)).count() as u64;
    Counts { tp, fp: pairs.len() as u64 - tp, fn_: positives.saturating_sub(tp) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bx(x: f64) -> PixelBox {
        PixelBox { xmin: x, ymin: 0.0, xmax: x + 10.0, ymax: 30.0 }
    }

    #[test]
    fn ipaa_on_a_hand_made_case() {
        // View a: persons 1, 2, 3 and a background box; view b: persons 1, 2, 4.
        let ta = [1, 2, 3, -5];
        let tb = [2, 1, 4];
        // Right: 1 (a0-b1), 3 (alone); wrong: 2 (a1 paired with b2) and 4
        // (in b only, yet paired).
        let pairs = [(0, 1), (1, 2)];
        // |L1 ∪ L2| = {1, 2, 3, 4}: 2 of 4 right.
        assert_eq!(ipaa_sample(&ta, &tb, &pairs), Some(0.5));
        // A background box paired with person 4's box makes 4 wrong.
        assert_eq!(ipaa_sample(&ta, &tb, &[(0, 1), (1, 0), (3, 2)]), Some(0.75));
        assert_eq!(ipaa_sample(&ta, &tb, &[(0, 1), (1, 0)]), Some(1.0));
        assert_eq!(ipaa_sample(&[-1], &[], &[]), None);
        let i = Ipaa::of(&[1.0, 0.9, 0.75, 0.8999999999, 1.0]);
        assert_eq!((i.samples, i.ipaa_100, i.ipaa_90, i.ipaa_80), (5, 0.4, 0.8, 0.8));
    }

    #[test]
    fn pooled_counts_on_a_hand_made_case() {
        // Persons 1, 2 in both views, 3 only in a; one wrong pair (2 with 5).
        let c = pair_counts(&[1, 2, 3], &[5, 2, 1], &[(0, 2), (1, 0)]);
        assert_eq!((c.tp, c.fp, c.fn_), (1, 1, 1));
        assert_eq!(pairs_from_ids(&[7, 8, 9], &[9, 1, 7]), vec![(0, 2), (2, 0)]);
    }

    #[test]
    fn idf1_and_switches_on_a_scripted_sequence() {
        // Ground truth: person 1 at x = 0, person 2 at x = 100, 4 frames.
        // Prediction: id 10 follows person 1 for frames 0-1, then id 11 takes
        // over (one switch); person 2 is id 20 throughout except frame 3,
        // where it is missed; a false alarm (id 30) appears in frame 2.
        let gt = |_t: usize| vec![(1, bx(0.0)), (2, bx(100.0))];
        let frames = vec![
            TrackFrame { truth: gt(0), predicted: vec![(10, bx(0.0)), (20, bx(100.0))] },
            TrackFrame { truth: gt(1), predicted: vec![(10, bx(1.0)), (20, bx(100.0))] },
            TrackFrame { truth: gt(2), predicted: vec![(11, bx(0.0)), (20, bx(101.0)), (30, bx(300.0))] },
            TrackFrame { truth: gt(3), predicted: vec![(11, bx(0.0))] },
        ];
        let s = identity_scores(3, &frames);
        // 8 gt boxes, 8 predicted. Id matching: 1↔10 (2 frames) or 1↔11 (2),
        // 2↔20 (3): idtp = 2 + 3 = 5; IDF1 = 10 / 16.
        assert_eq!((s.gt_boxes, s.predicted_boxes, s.idtp, s.idfp, s.idfn), (8, 8, 5, 3, 3));
        assert!((s.idf1 - 10.0 / 16.0).abs() < 1e-12);
        assert_eq!(s.id_switches, 1);
        // Two people whose ids swap mid-way: two switches.
        let swap = vec![
            TrackFrame { truth: gt(0), predicted: vec![(10, bx(0.0)), (20, bx(100.0))] },
            TrackFrame { truth: gt(1), predicted: vec![(20, bx(0.0)), (10, bx(100.0))] },
        ];
        assert_eq!(identity_scores(1, &swap).id_switches, 2);
        // A box below the IoU threshold never matches.
        let far = vec![TrackFrame { truth: vec![(1, bx(0.0))], predicted: vec![(10, bx(6.0))] }];
        let s = identity_scores(1, &far);
        assert_eq!((s.idtp, s.id_switches), (0, 0));
    }
}
