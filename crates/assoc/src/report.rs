//! Human-readable tables in the layout of the paper's Table 2, and the
//! paper's own figures to compare against.

use crate::eval::PairResult;

/// One row of the paper's Table 2 (best configuration per pair).
#[derive(Clone, Copy, Debug)]
pub struct PaperRow {
    /// The camera pair, 1-based (the paper's numbering).
    pub pair: [usize; 2],
    /// Precision, in percent.
    pub precision: f64,
    /// Recall, in percent.
    pub recall: f64,
    /// F1, in percent.
    pub f1: f64,
    /// The best configuration's confidence threshold theta.
    pub theta: f64,
    /// The best configuration's distance coefficient sigma, pixels at 1280x720.
    pub sigma: f64,
    /// The best configuration's metric, `M4` or `M5`.
    pub metric: &'static str,
}

/// Kathein, Hernandez, Medeiros — Table 2, in percent (docs/METHOD.md §3).
/// Real WILDTRACK, LoFTR, 1280x720.
pub const PAPER_TABLE2: [PaperRow; 8] = [
    PaperRow { pair: [1, 4], precision: 98.72, recall: 97.05, f1: 97.88, theta: 0.4, sigma: 10.0, metric: "M5" },
    PaperRow { pair: [1, 7], precision: 75.70, recall: 98.14, f1: 85.47, theta: 0.0, sigma: 10.0, metric: "M4" },
    PaperRow { pair: [4, 7], precision: 42.79, recall: 94.33, f1: 58.87, theta: 0.0, sigma: 10.0, metric: "M5" },
    PaperRow { pair: [1, 6], precision: 40.57, recall: 91.40, f1: 56.20, theta: 0.0, sigma: 10.0, metric: "M4" },
    PaperRow { pair: [5, 7], precision: 25.03, recall: 94.23, f1: 39.56, theta: 0.0, sigma: 20.0, metric: "M5" },
    PaperRow { pair: [6, 7], precision: 19.32, recall: 78.88, f1: 31.04, theta: 0.0, sigma: 10.0, metric: "M5" },
    PaperRow { pair: [2, 3], precision: 17.22, recall: 93.96, f1: 29.10, theta: 0.0, sigma: 10.0, metric: "M4" },
    PaperRow { pair: [5, 6], precision: 13.34, recall: 96.38, f1: 23.44, theta: 0.0, sigma: 10.0, metric: "M5" },
];

/// The paper's eight pairs in its Table 2 order.
pub fn paper_pairs() -> Vec<[usize; 2]> {
    PAPER_TABLE2.iter().map(|r| r.pair).collect()
}

/// The paper's row for a 1-based camera pair, if the paper reports it.
pub fn paper_row(pair: [usize; 2]) -> Option<&'static PaperRow> {
    PAPER_TABLE2.iter().find(|r| r.pair == pair)
}

fn param(r: &PairResult, key: &str) -> String {
    match r.parameters.get(key) {
        Some(serde_json::Value::Number(n)) => n.to_string(),
        Some(serde_json::Value::String(s)) => s.clone(),
        _ => "-".to_string(),
    }
}

/// A Markdown table like the paper's Table 2, one row per result, with the
/// paper's F1 for the same pair beside ours.
pub fn table2_markdown(results: &[PairResult]) -> String {
    let mut s = String::from(
        "| pair | precision % | recall % | F1 % | theta | sigma | metric | frames | paper F1 % |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        let paper = paper_row(r.pair.one_based()).map(|p| format!("{:.2}", p.f1)).unwrap_or_else(|| "-".into());
        s.push_str(&format!(
            "| {} | {:.2} | {:.2} | {:.2} | {} | {} | {} | {} | {} |\n",
            r.pair,
            100.0 * r.scores.precision,
            100.0 * r.scores.recall,
            100.0 * r.scores.f1,
            param(r, "theta"),
            param(r, "sigma"),
            r.method,
            r.scores.frames,
            paper
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::counts::{Counts, FrameCounts};
    use mvassoc_datasets::CameraIndex;

    #[test]
    fn table_has_a_row_per_result_and_the_paper_figure() {
        let r = PairResult::new(
            (CameraIndex(0), CameraIndex(3)),
            "geometric",
            serde_json::json!({"tau": 0.05}),
            vec![FrameCounts { frame: 0, counts: Counts { tp: 3, fp: 1, fn_: 0 } }],
        );
        let t = table2_markdown(&[r]);
        assert!(t.contains("| 1,4 | 75.00 | 100.00 | 85.71 | - | - | geometric | 1 | 97.88 |"), "{t}");
        assert_eq!(paper_pairs().len(), 8);
    }
}
