//! `mvassoc robustness`: how association survives calibration error. The
//! dataset's calibration is perturbed at each level (docs/METHOD.md, the
//! calibration-error model; several seeds), every method is evaluated on the
//! chosen pairs, and the worst and mean F1 per method and level are written
//! with a plot of F1 against the error.

use crate::args::{BayesArgs, RunArgs, ThetaSigmaArgs};
use crate::common::write_output;
use anyhow::{Context, Result};
use mvassoc_geometry::{perturb_rig, CalibrationError};
use mvassoc_pipeline::figures::{robustness_plot, RobustnessSeries};
use mvassoc_pipeline::method::{Config, GroundKind, Method, PreparedPair};
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct RobustnessArgs {
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub bayes: BayesArgs,
    /// Calibration error levels, `DEG:CM` separated by commas (rotation in
    /// degrees about a random axis, camera-centre shift in cm in a random
    /// direction; WILDTRACK's own calibration is about 0.25:5).
    #[arg(long, default_value = "0:0,0.25:5,0.5:10,1:20", value_name = "LEVELS", value_parser = parse_levels, allow_hyphen_values = true)]
    pub levels: Levels,
    /// Random perturbations per level (seeds 0..N; the exact level runs once).
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub seeds: u64,
    #[command(flatten)]
    pub theta_sigma: ThetaSigmaArgs,
    /// Output folder: robustness.csv, robustness.md, robustness.png. The
    /// methods: the fixed-scale G, geometric without and with refinement, M5
    /// and fused (the last two need the dataset's images).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// The parsed `--levels`.
#[derive(Clone, Debug, PartialEq)]
pub struct Levels(pub Vec<CalibrationError>);

fn parse_levels(s: &str) -> Result<Levels, String> {
    let v = s
        .split(',')
        .map(|l| l.trim().parse::<CalibrationError>().map_err(|e| format!("--levels '{s}': {e} (write levels as DEG:CM, e.g. 0:0,0.25:5,1:20)")))
        .collect::<Result<Vec<_>, _>>()?;
    if v.is_empty() {
        return Err(format!("--levels '{s}' names no level"));
    }
    Ok(Levels(v))
}

/// The methods compared, as they are labelled in the outputs.
const VARIANTS: [&str; 5] = ["geometric (fixed G)", "geometric (no refinement)", "geometric", "M5", "fused"];

/// One evaluated row.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RobustnessRow {
    /// Rotation error, degrees.
    pub rotation_deg: f64,
    /// Centre error, cm.
    pub centre_cm: f64,
    /// Perturbation seed.
    pub seed: u64,
    /// 1-based pair.
    pub pair: [usize; 2],
    /// Method label.
    pub method: String,
    /// Scores.
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
}

/// Evaluates every variant on prepared pairs (refinement on) at one level:
/// the fixed-scale G (docs/METHOD.md §4, with tau), the robust geometry
/// without and with refinement, M5, and fused.
fn evaluate(pairs: &[PreparedPair], cfg: &Config, with_matches: bool) -> Vec<(String, [usize; 2], mvassoc_assoc::counts::Scores)> {
    use rayon::prelude::*;
    let robust = Config { ground_kind: GroundKind::Robust, ..*cfg };
    let fixed = Config { ground_kind: GroundKind::Fixed, ..*cfg };
    pairs
        .par_iter()
        .flat_map_iter(|p| {
            let mut out = Vec::new();
            let unrefined = p.with_refinement(false);
            let pair = [p.a.one_based(), p.b.one_based()];
            out.push((VARIANTS[0].to_string(), pair, p.evaluate(Method::Geometric, &fixed).scores));
            out.push((VARIANTS[1].to_string(), pair, unrefined.evaluate(Method::Geometric, &robust).scores));
            out.push((VARIANTS[2].to_string(), pair, p.evaluate(Method::Geometric, &robust).scores));
            if with_matches {
                out.push((VARIANTS[3].to_string(), pair, p.evaluate(Method::M5, &robust).scores));
                out.push((VARIANTS[4].to_string(), pair, p.evaluate(Method::Fused, &robust).scores));
            }
            out
        })
        .collect()
}

fn level_label(l: &CalibrationError) -> String {
    format!("{}°, {} cm", l.rotation_deg, l.centre_cm)
}

pub fn run(args: &RobustnessArgs) -> Result<()> {
    anyhow::ensure!(args.seeds >= 1, "--seeds must be at least 1");
    let cfg = args.theta_sigma.config(&args.bayes, &args.run);
    cfg.validate().map_err(anyhow::Error::msg)?;
    let ds = args.run.dataset.open()?;
    let md = robustness(&args.run, &ds, &cfg, &args.levels.0, args.seeds, None, &args.out)?;
    print!("{md}");
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

/// Perturbs `ds`'s calibration at every level and seed, evaluates the four
/// variants, writes robustness.csv / .md / .png into `out` and returns the
/// Markdown table. `matcher`: an already loaded matcher to reuse.
pub fn robustness(
    run: &RunArgs,
    ds: &mvassoc_datasets::Dataset,
    cfg: &Config,
    levels: &[CalibrationError],
    seeds: u64,
    matcher: Option<&dyn mvassoc_matchers::Matcher>,
    out: &std::path::Path,
) -> Result<String> {
    let with_matches = ds.has_images;
    if !with_matches {
        eprintln!("note: {} has no images: only the geometric methods are evaluated (M5 and fused need the frames)", ds.root.display());
    }
    let loaded = if with_matches && matcher.is_none() { Some(run.matcher.load()?) } else { None };
    let matcher = matcher.or(loaded.as_deref());
    let mut rows: Vec<RobustnessRow> = Vec::new();
    let runs: Vec<(CalibrationError, u64)> = levels
        .iter()
        .flat_map(|l| {
            let n = if l.is_exact() { 1 } else { seeds };
            (0..n).map(move |s| (*l, s))
        })
        .collect();
    let bar = crate::progress::bar(runs.len() as u64, "calibration levels");
    for (k, &(level, seed)) in runs.iter().enumerate() {
        bar.set_message(format!("{} seed {seed}", level_label(&level)));
        let mut perturbed = ds.clone();
        perturbed.cameras = perturb_rig(&ds.cameras, level, ds.description.units_per_cm, seed);
        let prepared = run
            .prepare_on(&perturbed, with_matches, matcher)
            .with_context(|| format!("calibration error {} (seed {seed})", level_label(&level)))?;
        for (method, pair, s) in evaluate(&prepared.pairs, cfg, with_matches) {
            rows.push(RobustnessRow {
                rotation_deg: level.rotation_deg,
                centre_cm: level.centre_cm,
                seed,
                pair,
                method,
                precision: s.precision,
                recall: s.recall,
                f1: s.f1,
            });
        }
        bar.set_position(k as u64 + 1);
    }
    bar.finish_and_clear();
    let (md, series) = summarise(levels, &rows, &ds.root.display().to_string());
    write_output(&out.join("robustness.csv"), &csv(&rows)).context("writing robustness.csv")?;
    write_output(&out.join("robustness.md"), &md).context("writing robustness.md")?;
    let labels: Vec<String> = levels.iter().map(level_label).collect();
    robustness_plot(&out.join("robustness.png"), "F1 against calibration error", &labels, &series)?;
    Ok(md)
}

fn csv(rows: &[RobustnessRow]) -> String {
    let mut s = String::from("rotation_deg,centre_cm,seed,pair,method,precision,recall,f1\n");
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{}-{},{},{:.6},{:.6},{:.6}",
            r.rotation_deg, r.centre_cm, r.seed, r.pair[0], r.pair[1], r.method, r.precision, r.recall, r.f1
        );
    }
    s
}

/// The worst and mean F1 per method and level (Markdown), and the plot's series.
pub fn summarise(levels: &[CalibrationError], rows: &[RobustnessRow], dataset: &str) -> (String, Vec<RobustnessSeries>) {
    let methods: Vec<&str> = VARIANTS.iter().copied().filter(|m| rows.iter().any(|r| r.method == *m)).collect();
    let mut md = format!("# Robustness to calibration error on {dataset}\n\nF1 % per method: worst (pair, seed) / mean over pairs and seeds.\n\n| calibration error |");
    for m in &methods {
        let _ = write!(md, " {m} |");
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(methods.len()));
    md.push('\n');
    let mut series: Vec<RobustnessSeries> =
        methods.iter().map(|m| RobustnessSeries { name: m.to_string(), mean: Vec::new(), worst: Vec::new() }).collect();
    for l in levels {
        let _ = write!(md, "| {} |", level_label(l));
        for (k, m) in methods.iter().enumerate() {
            let sel: Vec<&RobustnessRow> =
                rows.iter().filter(|r| r.method == *m && r.rotation_deg == l.rotation_deg && r.centre_cm == l.centre_cm).collect();
            if sel.is_empty() {
                md.push_str(" - |");
                series[k].mean.push(f64::NAN);
                series[k].worst.push(f64::NAN);
                continue;
            }
            let worst = sel.iter().min_by(|a, b| a.f1.total_cmp(&b.f1)).expect("non-empty");
            let mean = sel.iter().map(|r| r.f1).sum::<f64>() / sel.len() as f64;
            let _ = write!(
                md,
                " {:.1} ({},{} s{}) / {:.1} |",
                100.0 * worst.f1,
                worst.pair[0],
                worst.pair[1],
                worst.seed,
                100.0 * mean
            );
            series[k].mean.push(mean);
            series[k].worst.push(worst.f1);
        }
        md.push('\n');
    }
    (md, series)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_levels_and_rejects_malformed_ones() {
        let l = parse_levels("0:0,0.25:5,1:20").unwrap();
        assert_eq!(l.0.len(), 3);
        assert_eq!(l.0[2], CalibrationError { rotation_deg: 1.0, centre_cm: 20.0 });
        for bad in ["", "1", "1:x", "0.25:5,", "-1:5"] {
            assert!(parse_levels(bad).is_err(), "{bad}");
        }
    }
}
