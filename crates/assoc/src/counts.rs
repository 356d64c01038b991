//! The counts and scores of docs/METHOD.md §2.1 (true/false positives and false negatives,
//! micro-averaged precision, recall and F1): the vocabulary that both the pairwise protocol
//! (`eval`) and the scoring with detections (`detection`) speak, kept apart from both so that
//! neither has to import the other for it.

use serde::Serialize;

/// True positives, false positives, false negatives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// True positives: predicted pairs whose boxes carry the same personID.
    pub tp: u64,
    /// False positives: predicted pairs of two different persons.
    pub fp: u64,
    /// False negatives: persons with a box in both views that were not predicted
    /// (`fn` in JSON; `fn` is a Rust keyword).
    #[serde(rename = "fn")]
    pub fn_: u64,
}

impl Counts {
    /// Adds `o` into `self` (micro-averaging sums counts before dividing).
    pub fn add(&mut self, o: Counts) {
        self.tp += o.tp;
        self.fp += o.fp;
        self.fn_ += o.fn_;
    }
    /// tp / (tp + fp); 0 when nothing was predicted.
    pub fn precision(&self) -> f64 {
        ratio(self.tp, self.tp + self.fp)
    }
    /// tp / (tp + fn); 0 when there is nothing to find.
    pub fn recall(&self) -> f64 {
        ratio(self.tp, self.tp + self.fn_)
    }
    /// The harmonic mean of precision and recall; 0 when both are 0.
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r > 0.0 {
            2.0 * p * r / (p + r)
        } else {
            0.0
        }
    }
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 {
        0.0
    } else {
        a as f64 / b as f64
    }
}

/// Counts of one frame.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct FrameCounts {
    /// The frame id (the annotation file's number, e.g. 5 for `00000005.json`).
    pub frame: u32,
    /// The frame's counts (flattened into `tp`, `fp`, `fn` in JSON).
    #[serde(flatten)]
    pub counts: Counts,
}

/// Counts pooled over a pair's frames and the scores from them: what both `results.json`
/// (per method) and `grid.csv` (per sweep configuration) list.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Scores {
    /// Number of frames scored.
    pub frames: usize,
    /// True positives over all frames.
    pub tp: u64,
    /// False positives over all frames.
    pub fp: u64,
    /// False negatives over all frames (`fn` in JSON).
    #[serde(rename = "fn")]
    pub fn_: u64,
    /// Micro-averaged precision, a fraction in [0, 1].
    pub precision: f64,
    /// Micro-averaged recall, a fraction in [0, 1].
    pub recall: f64,
    /// Micro-averaged F1, a fraction in [0, 1].
    pub f1: f64,
}

impl Scores {
    /// Sums the per-frame counts, then divides (micro average, docs/METHOD.md §2.1).
    pub fn pooled(per_frame: &[FrameCounts]) -> Self {
        let mut total = Counts::default();
        for f in per_frame {
            total.add(f.counts);
        }
        Self::of(per_frame.len(), total)
    }

    /// The scores of counts already pooled over `frames` frames.
    pub fn of(frames: usize, total: Counts) -> Self {
        Self {
            frames,
            tp: total.tp,
            fp: total.fp,
            fn_: total.fn_,
            precision: total.precision(),
            recall: total.recall(),
            f1: total.f1(),
        }
    }
}
