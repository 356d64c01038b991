//! The evaluation protocol of docs/METHOD.md §2.1: for a pair (a, b) and a frame, the
//! ground-truth positives are the persons with a box in both views; a
//! predicted pair is a true positive when both boxes carry the same
//! personID. Counts are summed over frames before dividing (micro average).

use mvassoc_datasets::{CameraIndex, FrameAnnotations};
use serde::Serialize;

use crate::counts::{Counts, FrameCounts, Scores};

/// The boxes of one frame in the two views of a pair, with the personID
/// behind each box (used only for scoring, never for association).
#[derive(Clone, Debug)]
pub struct PairFrame {
    /// The boxes visible in view a, in annotation order; pixels as the
    /// annotations give them (native resolution, OpenCV convention).
    pub boxes_a: Vec<mvassoc_geometry::PixelBox>,
    /// The boxes visible in view b, in annotation order.
    pub boxes_b: Vec<mvassoc_geometry::PixelBox>,
    /// personID of each box of `boxes_a` (same index).
    pub ids_a: Vec<i64>,
    /// personID of each box of `boxes_b` (same index).
    pub ids_b: Vec<i64>,
}

impl PairFrame {
    /// The boxes of views `a` and `b` (0-based cameras) in one frame's
    /// annotations; persons not visible in a view have no box there.
    pub fn new(ann: &FrameAnnotations, a: CameraIndex, b: CameraIndex) -> Self {
        let (ba, bb) = (ann.boxes_in(a), ann.boxes_in(b));
        Self {
            ids_a: ba.iter().map(|(k, _)| ann.persons[*k].person_id).collect(),
            ids_b: bb.iter().map(|(k, _)| ann.persons[*k].person_id).collect(),
            boxes_a: ba.into_iter().map(|(_, b)| b).collect(),
            boxes_b: bb.into_iter().map(|(_, b)| b).collect(),
        }
    }

    /// Scores predicted pairs `(i, j)` (0-based indices into `boxes_a`,
    /// `boxes_b`; each box at most once) by docs/METHOD.md §2.1.
    pub fn score(&self, pairs: &[(usize, usize)]) -> Counts {
        let positives = self.ids_a.iter().filter(|id| self.ids_b.contains(id)).count() as u64;
        let tp = pairs.iter().filter(|&&(i, j)| self.ids_a[i] == self.ids_b[j]).count() as u64;
        Counts { tp, fp: pairs.len() as u64 - tp, fn_: positives - tp }
    }
}

/// A camera pair, 0-based inside (`CameraIndex`); written as the 1-based
/// `[a, b]` users read (the paper's numbering) and displayed as `a,b`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct CameraPair {
    /// View a.
    pub a: CameraIndex,
    /// View b.
    pub b: CameraIndex,
}

impl CameraPair {
    /// The pair of two cameras.
    pub fn new(a: CameraIndex, b: CameraIndex) -> Self {
        Self { a, b }
    }
    /// 1-based camera numbers, as in the paper.
    pub fn one_based(self) -> [usize; 2] {
        [self.a.one_based(), self.b.one_based()]
    }
}

impl std::fmt::Display for CameraPair {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{},{}", self.a.one_based(), self.b.one_based())
    }
}

impl Serialize for CameraPair {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.one_based().serialize(s)
    }
}

/// The result of one method on one camera pair: what `results.json` lists.
#[derive(Clone, Debug, Serialize)]
pub struct PairResult {
    /// The pair (written 1-based, as in the paper).
    pub pair: CameraPair,
    /// Counts and micro-averaged scores over the frames (flattened in JSON).
    #[serde(flatten)]
    pub scores: Scores,
    /// The method's name as written in `results.json` (`M4`, `M5`,
    /// `geometric`, `M4+geometric`, `M5+geometric`, `fused`; docs/METHOD.md §7.5).
    pub method: String,
    /// The parameters the method used (e.g. `tau`, `theta`, `sigma`, `alpha`),
    /// as a JSON object.
    pub parameters: serde_json::Value,
    /// What self-refinement did to the pair's ground homography (methods
    /// that use the robust ground model).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refinement: Option<crate::refine::Refinement>,
    /// With detections (docs/METHOD.md §5.2): the scores whose false
    /// negatives are every person with a ground-truth box in both views.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub end_to_end: Option<Scores>,
    /// With detections: the scores whose false negatives are only the persons
    /// detected in both views (the same as the top-level scores).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub association: Option<Scores>,
    /// With detections: the highest end-to-end F1 any association could reach
    /// with these detections, pairing every person detected in both views and
    /// nothing else (precision 1, recall = persons detected in both views /
    /// persons with a ground-truth box in both): what the detector allows.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub end_to_end_bound: Option<f64>,
    /// With detections: the detector's scores in the pair's two views.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detection: Option<[crate::detection::DetectionScores; 2]>,
    /// The counts of every frame, in evaluation order.
    pub per_frame: Vec<FrameCounts>,
}

/// The highest end-to-end F1 of a pair (see [`PairResult::end_to_end_bound`])
/// from its association-only and end-to-end scores of the same answers: both
/// have the same TPs, so `tp + fn` counts the persons detected in both views in
/// the one and the persons with ground truth in both in the other. `None`
/// when no person has ground truth in both views.
pub fn end_to_end_bound(association: &Scores, end_to_end: &Scores) -> Option<f64> {
    let positives = end_to_end.tp + end_to_end.fn_;
    (positives > 0).then(|| {
        let r = (association.tp + association.fn_) as f64 / positives as f64;
        2.0 * r / (1.0 + r)
    })
}

impl PairResult {
    /// A result for the 0-based cameras `pair`, pooling `per_frame` into
    /// [`Self::scores`]; no refinement recorded.
    pub fn new(
        pair: (CameraIndex, CameraIndex),
        method: &str,
        parameters: serde_json::Value,
        per_frame: Vec<FrameCounts>,
    ) -> Self {
        Self {
            pair: CameraPair::new(pair.0, pair.1),
            scores: Scores::pooled(&per_frame),
            method: method.to_string(),
            parameters,
            refinement: None,
            end_to_end: None,
            association: None,
            end_to_end_bound: None,
            detection: None,
            per_frame,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mvassoc_geometry::PixelBox;

    #[test]
    fn end_to_end_bound_is_perfect_association_of_the_detected() {
        // 8 persons with ground truth in both views, 6 of them detected in both;
        // the method paired 5 right, 1 wrong, missed 1 detected person.
        let a = Scores::of(1, Counts { tp: 5, fp: 1, fn_: 1 });
        let e = Scores::of(1, Counts { tp: 5, fp: 1, fn_: 3 });
        // Perfect association of the 6: precision 1, recall 6/8, F1 2·0.75/1.75.
        let b = end_to_end_bound(&a, &e).unwrap();
        assert!((b - 6.0 / 7.0).abs() < 1e-12, "{b}");
        assert!(b > e.f1);
        assert_eq!(end_to_end_bound(&Scores::of(1, Counts::default()), &Scores::of(1, Counts::default())), None);
    }

    #[test]
    fn scores_a_frame() {
        let b = PixelBox { xmin: 0.0, ymin: 0.0, xmax: 1.0, ymax: 1.0 };
        let f = PairFrame { boxes_a: vec![b; 3], boxes_b: vec![b; 3], ids_a: vec![1, 2, 3], ids_b: vec![2, 1, 9] };
        // 1<->1 correct, 3<->9 wrong, person 2 missed.
        let c = f.score(&[(0, 1), (2, 2)]);
        assert_eq!(c, Counts { tp: 1, fp: 1, fn_: 1 });
        assert_eq!(c.precision(), 0.5);
        assert_eq!(c.recall(), 0.5);
        assert_eq!(c.f1(), 0.5);
    }

    #[test]
    fn micro_average_sums_before_dividing() {
        let per_frame = vec![
            FrameCounts { frame: 0, counts: Counts { tp: 9, fp: 1, fn_: 0 } },
            FrameCounts { frame: 5, counts: Counts { tp: 0, fp: 0, fn_: 10 } },
        ];
        let r = PairResult::new((CameraIndex(0), CameraIndex(3)), "geometric", serde_json::json!({}), per_frame);
        assert_eq!(r.pair.one_based(), [1, 4]);
        assert_eq!(r.pair.to_string(), "1,4");
        assert!((r.scores.precision - 0.9).abs() < 1e-12);
        assert!((r.scores.recall - 9.0 / 19.0).abs() < 1e-12);
        assert_eq!(Counts::default().f1(), 0.0);
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["fn"], 10);
        assert_eq!(json["pair"], serde_json::json!([1, 4]));
        assert_eq!(json["per_frame"][1]["fn"], 10);
    }
}
