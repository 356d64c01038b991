//! `mvassoc eval`: run an association method on camera pairs and score it
//! with the protocol of SPEC §2.

use crate::common::{parse_pairs, write_output, DatasetArgs};
use crate::matcher_args::MatcherArgs;
use anyhow::{Context, Result};
use mvassoc_assoc::eval::PairResult;
use mvassoc_assoc::report::table2_markdown;
use mvassoc_geometry::ImageSize;
use mvassoc_pipeline::cache::CorrespondenceCache;
use mvassoc_pipeline::matching::MatchingOptions;
use mvassoc_pipeline::method::{Config, Method};
use mvassoc_pipeline::run::{prepare, Prepared, RunSpec};
use std::path::PathBuf;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MethodArg {
    /// The paper's Bayesian metric on one frame (SPEC §1.7).
    M4,
    /// M4's masses summed over ±K frames along per-view IoU tracklets.
    M5,
    /// Calibrated ground-plane affinity G (SPEC §4): feet back-projected to
    /// Z = 0, G = exp(-d²/2s²). Needs no images and no matcher.
    Geometric,
    /// M4 x G.
    #[value(name = "m4+geometric")]
    M4Geometric,
    /// M5 x G.
    #[value(name = "m5+geometric")]
    M5Geometric,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::M4 => Method::M4,
            MethodArg::M5 => Method::M5,
            MethodArg::Geometric => Method::Geometric,
            MethodArg::M4Geometric => Method::M4Geometric,
            MethodArg::M5Geometric => Method::M5Geometric,
        }
    }
}

/// The run options shared by `eval`, `sweep` and `demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Camera pairs: `paper` (the paper's eight), `all`, or a list like 1-4,1-6.
    #[arg(long, default_value = "paper", value_name = "PAIRS")]
    pub pairs: String,
    /// Frames: `A-B` (ids A to B inclusive), `0,5,10`, or `first:N`. All when omitted.
    #[arg(long, value_name = "RANGE")]
    pub frames: Option<String>,
    /// Working resolution: frames, intrinsics and boxes are scaled to it.
    #[arg(long, default_value = "1280x720", value_name = "WxH")]
    pub size: ImageSize,
    /// Height of the plane of the homography and overlap masks, centimetres.
    #[arg(long, default_value_t = 100.0, value_name = "CM")]
    pub plane_height_cm: f64,
    #[command(flatten)]
    pub matcher: MatcherArgs,
    /// Correspondence cache folder (default: $MVASSOC_CACHE_DIR, else the XDG cache).
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
    /// Match again and store nothing.
    #[arg(long)]
    pub no_cache: bool,
}

impl RunArgs {
    /// Opens the dataset, resolves pairs and frames, loads the matcher when
    /// needed, and prepares every pair (matching with a progress bar).
    pub fn prepare(&self, needs_matches: bool) -> Result<(mvassoc_datasets::Dataset, Prepared)> {
        anyhow::ensure!(
            self.plane_height_cm.is_finite(),
            "--plane-height-cm {} is not a number",
            self.plane_height_cm
        );
        let ds = self.dataset.open()?;
        let pairs = parse_pairs(&self.pairs, ds.num_cameras())?;
        let frames = match &self.frames {
            Some(spec) => ds.select_frames(spec).map_err(anyhow::Error::msg)?,
            None => ds.frames.clone(),
        };
        let matcher = if needs_matches { Some(self.matcher.load()?) } else { None };
        let cache = (!self.no_cache)
            .then(|| CorrespondenceCache::new(self.cache_dir.clone().unwrap_or_else(CorrespondenceCache::default_dir)));
        let spec = RunSpec {
            dataset: &ds,
            pairs,
            frames,
            size: self.size,
            plane_height_cm: self.plane_height_cm,
            matcher: matcher.as_deref(),
            matching: MatchingOptions { size: self.size, cache },
        };
        let bar = crate::progress::bar(0, "matching");
        let prepared = prepare(&spec, &bar)?;
        if needs_matches {
            let s = &prepared.stats;
            eprintln!(
                "correspondences: {} computed, {} from cache{}",
                s.computed,
                s.reused,
                if s.invalid > 0 { format!(", {} unusable entries recomputed", s.invalid) } else { String::new() }
            );
        }
        Ok((ds, prepared))
    }
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Association method.
    #[arg(long, value_enum, default_value_t = MethodArg::M4)]
    pub method: MethodArg,
    /// Confidence threshold theta: correspondences below it are dropped.
    #[arg(long, default_value_t = 0.0)]
    pub theta: f64,
    /// Distance coefficient sigma (working pixels); 0 = no refactoring.
    #[arg(long, default_value_t = 10.0)]
    pub sigma: f64,
    /// Dirichlet prior mass alpha of M4/M5.
    #[arg(long, default_value_t = 1.0)]
    pub alpha: f64,
    /// Assignment gate: assigned pairs with affinity below tau are dropped.
    #[arg(long, default_value_t = 0.05, value_name = "T")]
    pub tau: f64,
    /// M5 window K: annotated frames on either side.
    #[arg(long, default_value_t = 2, value_name = "K")]
    pub window: usize,
    /// Ground distance scale s of the geometric affinity, centimetres.
    #[arg(long, default_value_t = 50.0, value_name = "S")]
    pub ground_sigma_cm: f64,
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
        Config {
            theta: self.theta,
            sigma: self.sigma,
            alpha: self.alpha,
            tau: self.tau,
            window: self.window,
            ground_sigma_cm: self.ground_sigma_cm,
        }
    }
}

pub fn run(args: &EvalArgs) -> Result<()> {
    let cfg = args.config();
    cfg.validate().map_err(anyhow::Error::msg)?;
    let method = Method::from(args.method);
    let (ds, prepared) = args.run.prepare(method.needs_matches())?;
    let results: Vec<PairResult> = prepared.pairs.iter().map(|p| p.evaluate(method, &cfg)).collect();
    let json = serde_json::to_string_pretty(&results)?;
    let table = table2_markdown(&results);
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
