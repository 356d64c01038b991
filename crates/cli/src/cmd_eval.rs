//! `mvassoc eval`: run an association method on camera pairs and score it
//! with the protocol of docs/METHOD.md §2.1.

use crate::args::{BayesArgs, MethodArg, RunArgs, ThetaSigmaArgs};
use crate::common::write_output;
use anyhow::{Context, Result};
use mvassoc_assoc::eval::PairResult;
use mvassoc_assoc::report::table2_markdown;
use mvassoc_pipeline::method::{Config, Method};
use mvassoc_pipeline::run::Prepared;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Association method.
    #[arg(long, value_enum, default_value_t = MethodArg::M4)]
    pub method: MethodArg,
    #[command(flatten)]
    pub theta_sigma: ThetaSigmaArgs,
    #[command(flatten)]
    pub bayes: BayesArgs,
    /// Output folder for results.json, table.md and figures.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Frames to draw (ids, e.g. 0,50): association and warp figures per pair.
    #[arg(long, value_name = "FRAMES")]
    pub draw: Option<String>,
    /// Print results.json to standard output (instead of the table).
    #[arg(long)]
    pub json: bool,
}

impl EvalArgs {
    pub fn config(&self) -> Config {
        self.theta_sigma.config(&self.bayes, &self.run)
    }
}

pub fn run(args: &EvalArgs) -> Result<()> {
    let cfg = args.config();
    cfg.validate().map_err(anyhow::Error::msg)?;
    let method = Method::from(args.method);
    let (ds, prepared) = args.run.prepare(method.needs_matches())?;
    let mut results: Vec<PairResult> = prepared.pairs.iter().map(|p| p.evaluate(method, &cfg)).collect();
    attach_detector_scores(&mut results, &prepared);
    let json = serde_json::to_string_pretty(&results)?;
    let mut table = table2_markdown(&results);
    table.push_str(&detections_markdown(&results));
    table.push_str(&refinement_markdown(&results));
    write_output(&args.out.join("results.json"), &json).context("writing results")?;
    write_output(&args.out.join("table.md"), &table).context("writing table")?;
    if let Some(spec) = &args.draw {
        draw(&ds, &prepared, spec, method, &cfg, &args.out.join("figures"))?;
    }
    if args.json {
        println!("{json}");
    } else {
        print!("{table}");
        eprintln!("wrote {}", args.out.display());
    }
    Ok(())
}

/// Association and warp figures for the frames named in `spec`.
pub fn draw(
    ds: &mvassoc_datasets::Dataset,
    prepared: &Prepared,
    spec: &str,
    method: Method,
    cfg: &Config,
    dir: &std::path::Path,
) -> Result<Vec<PathBuf>> {
    anyhow::ensure!(ds.has_images, "--draw needs the dataset's images (Image_subsets)");
    let wanted = ds.select_frames(spec).map_err(anyhow::Error::msg)?;
    let mut written = Vec::new();
    for (g, p) in prepared.geometries.iter().zip(&prepared.pairs) {
        for f in &wanted {
            let Some(t) = p.frame_ids.iter().position(|&id| id == f.0) else {
                anyhow::bail!("--draw: frame {} is not among the evaluated frames", f.0)
            };
            written.extend(mvassoc_pipeline::figures::draw_pair_frame(ds, g, p, t, method, cfg, dir)?);
        }
    }
    Ok(written)
}

/// With detections: each result gets its two views' detector scores.
pub fn attach_detector_scores(results: &mut [PairResult], prepared: &Prepared) {
    use mvassoc_assoc::detection::DetectionScores;
    if let Some(det) = &prepared.detector {
        let n = prepared.annotations.len();
        for r in results {
            let (a, b) = (r.pair.a, r.pair.b);
            r.detection = Some([DetectionScores::new(a, n, det[a.0]), DetectionScores::new(b, n, det[b.0])]);
        }
    }
}

/// With detections: end-to-end and association-only F1 per pair beside the
/// detector's recall and precision in both views, so the two can be told apart.
pub fn detections_markdown(results: &[PairResult]) -> String {
    let rows: Vec<&PairResult> = results.iter().filter(|r| r.end_to_end.is_some()).collect();
    if rows.is_empty() {
        return String::new();
    }
    let mut s = String::from(
        "\n| pair | method | end-to-end F1 % | association F1 % | end-to-end F1 the detections allow % | detector recall % (a, b) | detector precision % (a, b) |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let (e, a) = (r.end_to_end.expect("filtered"), r.association.unwrap_or(r.scores));
        let d = r.detection.unwrap_or_default();
        s.push_str(&format!(
            "| {} | {} | {:.2} | {:.2} | {} | {:.1}, {:.1} | {:.1}, {:.1} |\n",
            r.pair,
            r.method,
            100.0 * e.f1,
            100.0 * a.f1,
            r.end_to_end_bound.map_or("-".to_string(), |b| format!("{:.2}", 100.0 * b)),
            100.0 * d[0].scores.recall,
            100.0 * d[1].scores.recall,
            100.0 * d[0].scores.precision,
            100.0 * d[1].scores.precision
        ));
    }
    s
}

/// What refinement did per pair (robust methods only): the median foot
/// transfer residual before and after, and which start was kept.
pub fn refinement_markdown(results: &[PairResult]) -> String {
    let rows: Vec<&PairResult> = results.iter().filter(|r| r.refinement.is_some()).collect();
    if rows.is_empty() {
        return String::new();
    }
    let mut s = String::from(
        "\n| pair | method | refinement | foot residual before px | after px | pairs used | uncertainty scale |\n|---|---|---|---|---|---|---|\n",
    );
    let px = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    for r in rows {
        let f = r.refinement.as_ref().expect("filtered");
        s.push_str(&format!(
            "| {} | {} | {:?} | {} | {} | {} | {:.2} |\n",
            r.pair,
            r.method,
            f.start,
            px(f.residual_before_px),
            px(f.residual_after_px),
            f.pairs,
            f.uncertainty_scale
        ));
    }
    s
}
