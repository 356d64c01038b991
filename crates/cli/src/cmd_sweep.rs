//! `mvassoc sweep`: the paper's 48 configurations per pair (docs/METHOD.md §2.2) from
//! cached correspondences, Table 2 beside the paper's, and F1 heatmaps.

use crate::args::{BayesArgs, RunArgs};
use crate::common::write_output;
use anyhow::Result;
use mvassoc_pipeline::figures::f1_heatmap;
use mvassoc_pipeline::method::{Config, PreparedPair};
use mvassoc_pipeline::sweep::{best_per_pair, grid_csv, sweep, table2_csv, table2_markdown, GridRow, METRICS};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub bayes: BayesArgs,
    /// Output folder: table2.md, table2.csv, grid.csv, heatmaps/.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Print the best configurations as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Runs the sweep on prepared pairs and writes its files; returns the grid
/// and the best row per pair.
pub fn sweep_and_write(pairs: &[PreparedPair], base: &Config, out: &Path, title: &str) -> Result<(Vec<GridRow>, Vec<GridRow>)> {
    let t0 = std::time::Instant::now();
    let rows = sweep(pairs, base, &crate::progress::bar(0, "sweeping"));
    let secs = t0.elapsed().as_secs_f64();
    eprintln!("sweep: {} evaluations over {} frames in {secs:.2} s", rows.len(), pairs.first().map_or(0, |p| p.frames.len()));
    let best = best_per_pair(&rows);
    write_output(&out.join("table2.md"), &table2_markdown(&best, title))?;
    write_output(&out.join("table2.csv"), &table2_csv(&best))?;
    write_output(&out.join("grid.csv"), &grid_csv(&rows))?;
    let bar = crate::progress::bar((pairs.len() * METRICS.len()) as u64, "heatmaps");
    for p in pairs {
        let pair = mvassoc_assoc::eval::CameraPair::new(p.a, p.b);
        let [a, b] = pair.one_based();
        for m in METRICS {
            let cells: Vec<&GridRow> = rows.iter().filter(|r| r.pair == pair && r.metric == m).collect();
            let path = out.join("heatmaps").join(format!("f1_{a}-{b}_{m}.png"));
            f1_heatmap(&path, &format!("F1 % - pair ({a},{b}) {m}"), &cells)?;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    Ok((rows, best))
}

pub fn run(args: &SweepArgs) -> Result<()> {
    let base: Config = args.bayes.config(&args.run);
    base.validate().map_err(anyhow::Error::msg)?;
    let (ds, prepared) = args.run.prepare(true)?;
    let title = format!("# Table 2 on {} ({} frames)", ds.root.display(), prepared.annotations.len());
    let (_, best) = sweep_and_write(&prepared.pairs, &base, &args.out, &title)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&best)?);
    } else {
        print!("{}", std::fs::read_to_string(args.out.join("table2.md"))?);
        eprintln!("wrote {}", args.out.display());
    }
    Ok(())
}
