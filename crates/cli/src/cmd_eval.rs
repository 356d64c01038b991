//! `mvassoc eval`: run an association method on camera pairs and score it
//! with the protocol of SPEC §2.

use crate::common::{parse_pairs, write_output, DatasetArgs};
use anyhow::{Context, Result};
use mvassoc_assoc::eval::PairResult;
use mvassoc_assoc::geometric::{evaluate_pair, GeometricParams};
use mvassoc_assoc::report::table2_markdown;
use rayon::prelude::*;
use std::path::PathBuf;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Calibrated ground-plane affinity G (SPEC §4): feet back-projected to
    /// Z = 0, G = exp(-d^2 / 2 s^2). Needs no images.
    Geometric,
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Camera pairs: `paper` (the paper's eight), `all`, or a list like 1-4,1-6.
    #[arg(long, default_value = "paper", value_name = "PAIRS")]
    pub pairs: String,
    /// Association method.
    #[arg(long, value_enum, default_value_t = Method::Geometric)]
    pub method: Method,
    /// Frames: `A-B` (ids A to B inclusive), `0,5,10`, or `first:N`. All when omitted.
    #[arg(long, value_name = "RANGE")]
    pub frames: Option<String>,
    /// Assignment gate: assigned pairs with affinity below tau are dropped.
    #[arg(long, default_value_t = 0.05, value_name = "T")]
    pub tau: f64,
    /// Ground distance scale s of the geometric affinity, in centimetres.
    #[arg(long, default_value_t = 50.0, value_name = "S")]
    pub ground_sigma_cm: f64,
    /// Output folder for results.json and table.md.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Also print results.json to standard output (instead of the table).
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &EvalArgs) -> Result<()> {
    anyhow::ensure!(args.tau.is_finite() && args.tau >= 0.0, "--tau {} must be a non-negative number", args.tau);
    anyhow::ensure!(
        args.ground_sigma_cm.is_finite() && args.ground_sigma_cm > 0.0,
        "--ground-sigma-cm {} must be a positive number",
        args.ground_sigma_cm
    );
    let ds = args.dataset.open()?;
    let pairs = parse_pairs(&args.pairs, ds.num_cameras())?;
    let frames = match &args.frames {
        Some(spec) => ds.select_frames(spec).map_err(anyhow::Error::msg)?,
        None => ds.frames.clone(),
    };
    let annotations = frames
        .par_iter()
        .map(|&f| ds.annotations(f))
        .collect::<Result<Vec<_>, _>>()?;
    let results: Vec<PairResult> = match args.method {
        Method::Geometric => {
            let params = GeometricParams { ground_sigma_cm: args.ground_sigma_cm, tau: args.tau };
            pairs.iter().map(|&p| evaluate_pair(&ds.description, &ds.cameras, &annotations, p, params)).collect()
        }
    };
    let json = serde_json::to_string_pretty(&results)?;
    let table = table2_markdown(&results);
    write_output(&args.out.join("results.json"), &json).context("writing results")?;
    write_output(&args.out.join("table.md"), &table).context("writing table")?;
    if args.json {
        println!("{json}");
    } else {
        print!("{table}");
        eprintln!("wrote {} and {}", args.out.join("results.json").display(), args.out.join("table.md").display());
    }
    Ok(())
}
