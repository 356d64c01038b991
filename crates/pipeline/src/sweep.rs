//! The paper's sweep (docs/METHOD.md §2.2): theta x sigma x metric = 4 x 6 x 2 = 48
//! configurations per pair, all from the same correspondences, and the best
//! configuration per pair by micro F1 (the paper's Table 2).

use crate::method::{Config, Method, PreparedPair};
use mvassoc_assoc::counts::Scores;
use mvassoc_assoc::report::paper_row;
use rayon::prelude::*;
use serde::Serialize;

pub const THETAS: [f64; 4] = [0.0, 0.2, 0.4, 0.6];
pub const SIGMAS: [f64; 6] = [0.0, 2.0, 5.0, 10.0, 20.0, 40.0];
pub const METRICS: [Method; 2] = [Method::M4, Method::M5];

/// One configuration on one pair.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct GridRow {
    /// The pair (written 1-based).
    pub pair: mvassoc_assoc::eval::CameraPair,
    /// M4 or M5 (written as its name).
    pub metric: Method,
    pub theta: f64,
    pub sigma: f64,
    #[serde(flatten)]
    pub scores: Scores,
}

/// Evaluates all 48 configurations on every prepared pair; `base` supplies
/// alpha, tau and the window. Rows are in (pair, metric, theta, sigma) order.
/// `progress` advances by one per evaluation.
pub fn sweep(prepared: &[PreparedPair], base: &Config, progress: &indicatif::ProgressBar) -> Vec<GridRow> {
    let jobs: Vec<(usize, Method, f64, f64)> = (0..prepared.len())
        .flat_map(|p| METRICS.into_iter().flat_map(move |m| THETAS.into_iter().flat_map(move |t| SIGMAS.into_iter().map(move |s| (p, m, t, s)))))
        .collect();
    progress.set_length(jobs.len() as u64);
    let rows = jobs
        .par_iter()
        .map(|&(p, metric, theta, sigma)| {
            let cfg = Config { theta, sigma, ..*base };
            let r = prepared[p].evaluate(metric, &cfg);
            progress.inc(1);
            GridRow {
                pair: r.pair,
                metric,
                theta,
                sigma,
                scores: r.scores,
            }
        })
        .collect();
    progress.finish_and_clear();
    rows
}

/// Per pair (in first-seen order) the row with the best F1; ties go to the
/// first row in grid order (smaller theta, then smaller sigma, M4 before M5).
pub fn best_per_pair(rows: &[GridRow]) -> Vec<GridRow> {
    let mut best: Vec<GridRow> = Vec::new();
    for r in rows {
        match best.iter_mut().find(|b| b.pair == r.pair) {
            Some(b) if r.scores.f1 > b.scores.f1 => *b = r.clone(),
            Some(_) => {}
            None => best.push(r.clone()),
        }
    }
    best
}

/// `table2.md`: ours beside the paper's figures.
pub fn table2_markdown(best: &[GridRow], title: &str) -> String {
    let mut s = format!(
        "{title}\n\n| pair | precision % | recall % | F1 % | theta | sigma | metric | frames | paper P % | paper R % | paper F1 % | paper config |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    );
    for r in best {
        let p = paper_row(r.pair.one_based());
        let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
        s.push_str(&format!(
            "| {},{} | {:.2} | {:.2} | {:.2} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.pair.one_based()[0],
            r.pair.one_based()[1],
            100.0 * r.scores.precision,
            100.0 * r.scores.recall,
            100.0 * r.scores.f1,
            r.theta,
            r.sigma,
            r.metric,
            r.scores.frames,
            f(p.map(|p| p.precision)),
            f(p.map(|p| p.recall)),
            f(p.map(|p| p.f1)),
            p.map_or("-".to_string(), |p| format!("theta {} sigma {} {}", p.theta, p.sigma, p.metric)),
        ));
    }
    s
}

/// `table2.csv`: the same columns, machine-readable.
pub fn table2_csv(best: &[GridRow]) -> String {
    let mut s = String::from("pair_a,pair_b,precision,recall,f1,theta,sigma,metric,frames,tp,fp,fn,paper_precision,paper_recall,paper_f1,paper_theta,paper_sigma,paper_metric\n");
    for r in best {
        let p = paper_row(r.pair.one_based());
        let opt = |v: Option<String>| v.unwrap_or_default();
        s.push_str(&format!(
            "{},{},{:.6},{:.6},{:.6},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.pair.one_based()[0], r.pair.one_based()[1], r.scores.precision, r.scores.recall, r.scores.f1, r.theta, r.sigma, r.metric, r.scores.frames, r.scores.tp, r.scores.fp, r.scores.fn_,
            opt(p.map(|p| format!("{:.4}", p.precision / 100.0))),
            opt(p.map(|p| format!("{:.4}", p.recall / 100.0))),
            opt(p.map(|p| format!("{:.4}", p.f1 / 100.0))),
            opt(p.map(|p| p.theta.to_string())),
            opt(p.map(|p| p.sigma.to_string())),
            opt(p.map(|p| p.metric.to_string())),
        ));
    }
    s
}

/// `grid.csv`: every configuration of every pair.
pub fn grid_csv(rows: &[GridRow]) -> String {
    let mut s = String::from("pair_a,pair_b,metric,theta,sigma,frames,tp,fp,fn,precision,recall,f1\n");
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{:.6},{:.6},{:.6}\n",
            r.pair.one_based()[0], r.pair.one_based()[1], r.metric, r.theta, r.sigma, r.scores.frames, r.scores.tp, r.scores.fp, r.scores.fn_, r.scores.precision, r.scores.recall, r.scores.f1
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(pair: [usize; 2], metric: &str, theta: f64, f1: f64) -> GridRow {
        let scores = Scores { frames: 1, tp: 0, fp: 0, fn_: 0, precision: f1, recall: f1, f1 };
        let c = |n| mvassoc_datasets::CameraIndex::from_one_based(n).unwrap();
        let pair = mvassoc_assoc::eval::CameraPair::new(c(pair[0]), c(pair[1]));
        GridRow { pair, metric: metric.parse().unwrap(), theta, sigma: 0.0, scores }
    }

    #[test]
    fn best_row_per_pair_with_first_on_ties() {
        let rows = vec![row([1, 4], "M4", 0.0, 0.5), row([1, 4], "M5", 0.2, 0.7), row([1, 4], "M5", 0.4, 0.7), row([2, 3], "M4", 0.0, 0.1)];
        let b = best_per_pair(&rows);
        assert_eq!(b.len(), 2);
        assert_eq!((b[0].metric, b[0].theta), (Method::M5, 0.2));
        assert_eq!(serde_json::to_value(&b[0]).unwrap()["metric"], "M5");
        let t = table2_markdown(&b, "# t");
        assert!(t.contains("| 1,4 | 70.00 | 70.00 | 70.00 | 0.2 | 0 | M5 | 1 | 98.72 | 97.05 | 97.88 |"), "{t}");
        assert_eq!(grid_csv(&rows).lines().count(), 5);
        assert!(table2_csv(&b).lines().nth(1).unwrap().starts_with("1,4,0.700000"));
        assert_eq!(THETAS.len() * SIGMAS.len() * METRICS.len(), 48);
    }
}
