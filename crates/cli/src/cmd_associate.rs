//! `mvassoc associate`: one identity per person across every camera and over
//! time (docs/METHOD.md §9), with identities.json, MOTChallenge files per
//! camera, ground.csv, metrics.json / metrics.md, a bird's-eye map and
//! mosaics of the views.

use crate::args::{BayesArgs, MethodArg, RunArgs, ThetaSigmaArgs, TrackArgs};
use crate::common::{camera, write_output};
use anyhow::{Context, Result};
use mvassoc_datasets::{CameraIndex, Dataset, FrameId};
use mvassoc_pipeline::associate::{associate, ground_csv, metrics_markdown, overlapping_pairs, AssociateOptions, Association};
use mvassoc_pipeline::method::{Config, Method};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Associates the boxes of all cameras at once.
///
/// Per frame, every box of every camera goes to exactly one person, with at
/// most one box per camera, by clustering the pairwise scores of all
/// overlapping camera pairs (so the answer is consistent around every cycle
/// of cameras), where a pair's score counts nothing for two boxes that the
/// pair's own one-to-one answer gives to others; persons are then tracked on
/// the ground plane so each keeps one id from frame to frame. Writes to --out: identities.json, mot/C1.txt
/// ... (MOTChallenge, the global ids), run.json (the inputs, for `mvassoc view`), ground.csv (frame, id, X, Y), metrics.json
/// and metrics.md (pooled F1 over all pairs, IPAA, cycle consistency, IDF1
/// and ID switches, each pair solved alone beside; the fused positions'
/// distance to the annotated ones; with --boxes, the detector's own F1, which
/// bounds IDF1, and, when the folder has the `sources/` that `synth
/// --detections` writes, the scores of a correct association of those boxes),
/// map.png and `mosaic_FRAME.png`.
#[derive(clap::Args, Debug)]
pub struct AssociateArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// Cameras to associate (1-based, e.g. 1,2,4); all when omitted. The
    /// evidence comes from every pair of them whose views overlap on the
    /// ground, or from --pairs when given.
    #[arg(long, value_name = "LIST")]
    pub cameras: Option<String>,
    /// The pairwise method whose scores are combined (`fused` needs the
    /// images and a matcher; `geometric` only the calibration).
    #[arg(long, value_enum, default_value_t = MethodArg::Fused)]
    pub method: MethodArg,
    #[command(flatten)]
    pub theta_sigma: ThetaSigmaArgs,
    #[command(flatten)]
    pub bayes: BayesArgs,
    #[command(flatten)]
    pub track: TrackArgs,
    /// Score each box pair as its camera pair's method does, without
    /// capping at 0 (no evidence) the box pairs that pair's own one-to-one
    /// answer contradicts (a box it gives to another box of the other view).
    /// Then a box within the gate of two persons can join the one seen in
    /// more views against what every pair seeing both says (docs/METHOD.md
    /// §9.1); for comparison with the results of before.
    #[arg(long)]
    pub no_pair_exclusivity: bool,
    /// Associate online, as the live service (`mvassoc serve`) does: each
    /// frame from itself and the frames before it, never a later one, with
    /// each pair's geometry re-estimated as frames accumulate (after 5
    /// frames, then 10, 20, ... and every 1,000, each refit taking effect 25
    /// frames after it starts; docs/METHOD.md §10). For a
    /// replayed dataset the identities equal those `serve` publishes.
    /// `geometric` and `fused` (M5's evidence over the frames before only,
    /// its weight fitted to the frames seen; `serve` runs `geometric`).
    #[arg(long)]
    pub online: bool,
    /// Track without the appearance cue. By default, when the dataset has
    /// its frames, the tracker also compares the colours of each person's
    /// torso and legs in the views a track and a person were both seen in
    /// (read once and cached beside the correspondences; batch and --online,
    /// where each frame's colours are its own: docs/METHOD.md §9.2).
    #[arg(long)]
    pub no_appearance: bool,
    /// Hand the matching to `mvassoc worker` processes through this NATS
    /// server (JetStream): one job per frame, the images uploaded to the
    /// object store `mvassoc_<--rig>_images`; the results equal the local run's.
    #[arg(long, value_name = "URL")]
    pub nats: Option<String>,
    /// With --nats: a credentials file.
    #[arg(long, value_name = "FILE", requires = "nats")]
    pub nats_creds: Option<PathBuf>,
    /// With --nats: the rig whose image store the frames go to.
    #[arg(long, default_value = "batch", value_name = "NAME", requires = "nats")]
    pub rig: String,
    /// Frames to draw as mosaics of the views (ids, e.g. 0,50); the first
    /// frame when omitted, none with `none`.
    #[arg(long, value_name = "FRAMES")]
    pub mosaic: Option<String>,
    /// Output folder.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Print metrics.json to standard output (instead of metrics.md).
    #[arg(long)]
    pub json: bool,
}

impl AssociateArgs {
    fn config(&self) -> Config {
        self.theta_sigma.config(&self.bayes, &self.run)
    }
}

/// The cameras of `--cameras` (all when omitted), checked against the dataset.
fn cameras(spec: Option<&str>, ds: &Dataset) -> Result<Vec<CameraIndex>> {
    let n = ds.num_cameras();
    let Some(spec) = spec else { return Ok((0..n).map(CameraIndex).collect()) };
    let mut v = spec
        .split(',')
        .map(|x| {
            let k: usize = x.trim().parse().map_err(|_| anyhow::anyhow!("--cameras '{spec}': '{x}' is not a camera number"))?;
            camera(k, n)
        })
        .collect::<Result<Vec<_>>>()?;
    v.sort();
    v.dedup();
    anyhow::ensure!(v.len() >= 2, "--cameras '{spec}': associating needs at least two cameras");
    Ok(v)
}

pub fn run(args: &AssociateArgs) -> Result<()> {
    let cfg = args.config();
    cfg.validate().map_err(anyhow::Error::msg)?;
    args.track.validate()?;
    let method = Method::from(args.method);
    anyhow::ensure!(
        !args.online || method == Method::Geometric || method == Method::Fused,
        "--online: the online association runs --method geometric or fused (not {method})"
    );
    let ds = args.run.dataset.open()?;
    let cams = cameras(args.cameras.as_deref(), &ds)?;
    let pairs = match &args.run.pairs {
        Some(p) => {
            let v = p.resolve(ds.num_cameras())?;
            if let Some(&(a, b)) = v.iter().find(|(a, b)| !cams.contains(a) || !cams.contains(b)) {
                anyhow::bail!("--pairs: pair {},{} is not a pair of the cameras associated (--cameras)", a.one_based(), b.one_based());
            }
            v
        }
        None => overlapping_pairs(&ds, &cams),
    };
    anyhow::ensure!(!pairs.is_empty(), "no two of the cameras {:?} see a common part of the ground", cams.iter().map(|c| c.one_based()).collect::<Vec<_>>());
    eprintln!("associating cameras {} over {} overlapping pairs", cams.iter().map(|c| c.to_string()).collect::<Vec<_>>().join(" "), pairs.len());
    let mut run = args.run.clone();
    // Online, the engine refines as frames come; the prepared pairs need no batch refinement.
    let online = match args.online {
        true => {
            let ground = run.ground.settings()?;
            run.ground.no_refine = true;
            Some(mvassoc_pipeline::online::OnlineSettings { schedule: mvassoc_pipeline::online::RefitSchedule::default(), ground })
        }
        false => None,
    };
    if let Some(url) = &args.nats {
        let rig = mvassoc_stream::Rig::new(&args.rig).map_err(|e| anyhow::anyhow!("--rig: {e}"))?;
        let conn = mvassoc_stream::Connection { url: url.clone(), creds: args.nats_creds.clone(), name: "mvassoc associate".into(), ..Default::default() };
        run.remote = Some(std::sync::Arc::new(mvassoc_stream::worker::NatsMatching::new(conn, &rig)));
    }
    let mut prepared = run.prepare_pairs(&ds, pairs, method.needs_matches(), None)?;
    if !args.no_appearance {
        read_colours(&ds, &mut prepared, &run)?;
    }
    let opts = AssociateOptions {
        method,
        cfg,
        tracker: args.track.options(&ds.description),
        pair_exclusivity: !args.no_pair_exclusivity,
        online,
    };
    let mosaic = match args.mosaic.as_deref() {
        Some("none") => Vec::new(),
        Some(spec) => ds.select_frames(spec).map_err(anyhow::Error::msg)?,
        None => prepared.annotations.first().map(|a| vec![a.frame]).unwrap_or_default(),
    };
    let r = associate_and_write(&ds, &args.run, &prepared, &cams, &opts, &args.out, &mosaic)?;
    let json = serde_json::to_string_pretty(&r.metrics)?;
    if args.json {
        println!("{json}");
    } else {
        print!("{}", metrics_markdown(&r.metrics));
        eprintln!("wrote {}", args.out.display());
    }
    Ok(())
}

/// The tracker's appearance cue for a batch run: each box's colours, when
/// the dataset has its frames (cached in `--cache-dir`'s `colours/` unless
/// `--no-cache`).
pub fn read_colours(ds: &Dataset, prepared: &mut mvassoc_pipeline::run::Prepared, run: &crate::args::RunArgs) -> Result<()> {
    if !ds.has_images {
        return Ok(());
    }
    let cache = (!run.no_cache).then(|| run.cache_dir.clone().unwrap_or_else(mvassoc_pipeline::cache::CorrespondenceCache::default_dir));
    prepared.colours = Some(mvassoc_pipeline::appearance::run_colours(ds, &prepared.annotations, cache.as_deref())?);
    Ok(())
}

/// Associates a prepared run and writes every output into `out`:
/// identities.json, run.json (the inputs, for `mvassoc view`), mot/,
/// ground.csv, metrics.json, metrics.md, map.png and a mosaic per frame of
/// `mosaic`.
pub fn associate_and_write(
    ds: &Dataset,
    run: &crate::args::RunArgs,
    prepared: &mvassoc_pipeline::run::Prepared,
    cams: &[CameraIndex],
    opts: &AssociateOptions,
    out: &Path,
    mosaic: &[FrameId],
) -> Result<Association> {
    let bar = crate::progress::bar(0, "associating");
    bar.set_message("all cameras");
    let r = associate(ds, prepared, cams, opts)?;
    bar.finish_and_clear();
    r.identities.write(&out.join("identities.json")).context("writing identities")?;
    run_record(run, opts.method, cams).write(out)?;
    // MOTChallenge confidences: the detector's, or 1 for annotation boxes.
    let conf = confidences(prepared, cams, &r);
    r.identities
        .write_mot(&out.join("mot"), |c, f, id| conf.get(&(c, f, id)).copied().unwrap_or(1.0))
        .context("writing mot/")?;
    write_output(&out.join("ground.csv"), &ground_csv(&r.identities))?;
    write_output(&out.join("metrics.json"), &serde_json::to_string_pretty(&r.metrics)?)?;
    write_output(&out.join("metrics.md"), &metrics_markdown(&r.metrics))?;
    mvassoc_pipeline::associate_figures::map(&out.join("map.png"), ds, cams, &r.identities)?;
    for f in mosaic {
        let Some(frame) = r.identities.frames.iter().find(|x| x.frame == f.0) else {
            anyhow::bail!("--mosaic: frame {} is not among the associated frames", f.0)
        };
        let img = mvassoc_pipeline::associate_figures::mosaic(ds, cams, frame)?;
        mvassoc_pipeline::figures::save_png(&out.join(format!("mosaic_{}.png", f.0)), &img)?;
    }
    Ok(r)
}

/// run.json: what the run was on, for `mvassoc view`.
pub(crate) fn run_record(run: &crate::args::RunArgs, method: Method, cams: &[CameraIndex]) -> mvassoc_report::RunRecord {
    use mvassoc_report::run_record::absolute;
    mvassoc_report::RunRecord {
        tool: "mvassoc associate".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        dataset: absolute(&run.dataset.dataset),
        calibration: run.dataset.calibration.as_deref().map(absolute),
        boxes: run.boxes.as_deref().map(absolute),
        method: method.to_string(),
        cameras: cams.iter().map(|c| c.one_based()).collect(),
    }
}

/// (1-based camera, frame, global id) → the detection's confidence, with --boxes.
fn confidences(prepared: &mvassoc_pipeline::run::Prepared, cams: &[CameraIndex], r: &Association) -> HashMap<(usize, u32, u64), f64> {
    let mut conf = HashMap::new();
    let Some(per_frame) = &prepared.confidences else { return conf };
    for (t, ann) in prepared.annotations.iter().enumerate() {
        for (k, &c) in cams.iter().enumerate() {
            for (&d, &id) in per_frame[t][c.0].iter().zip(&r.ids[t][k]) {
                conf.insert((c.one_based(), ann.frame.0, id), d);
            }
        }
    }
    conf
}
