//! `mvassoc view`: the interactive viewer of an `associate` run
//! (mvassoc-report's viewer; docs/METHOD.md §13).

use crate::common::DatasetArgs;
use anyhow::{Context, Result};
use mvassoc_datasets::identities::Identities;
use mvassoc_report::{build_viewer, RunRecord, ViewerOptions};
use std::path::{Path, PathBuf};

/// Build a viewer for an `associate` run: a static page (`viewer.html`,
/// works from `file://` and offline) with a frame slider and play/pause,
/// every view with its boxes coloured and labelled by global id, the
/// bird's-eye map with cameras, fields of view and tracks, an identity
/// highlighted everywhere when clicked, the ground truth as green/red links
/// per camera pair, a pair filter and left/right keys for frames.
///
/// The run's dataset (images, calibration, annotations) is the one its
/// run.json names, or --dataset. Without it (or without its images) the
/// views are blank boxes and the page says so.
///
/// The page's address holds what it shows, so a link opens the same view:
/// `viewer.html#frame=20&id=5&pair=1,4&truth=1`.
///
/// Example: `mvassoc associate --dataset D --method geometric --out run &&
/// mvassoc view --run run` then open run/viewer.html.
#[derive(clap::Args, Debug)]
pub struct ViewArgs {
    /// The run folder: identities.json (required), metrics.json and run.json (if there).
    #[arg(long, value_name = "DIR")]
    pub run: PathBuf,
    /// The dataset the run was on (default: the one its run.json names).
    #[arg(long, value_name = "DIR")]
    pub dataset: Option<PathBuf>,
    /// Calibration instead of the dataset's (as associate's --calibration;
    /// default: the run's, from run.json).
    #[arg(long, value_name = "FILE", requires = "dataset")]
    pub calibration: Option<PathBuf>,
    /// Output folder (default: the run folder): viewer.html, viewer_data.js, viewer_frames/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Width of the views' reduced images in pixels.
    #[arg(long, default_value_t = 640, value_name = "PX")]
    pub image_width: u32,
    /// Show every Nth frame of the run (a long run's images add up: 7 views
    /// x 400 frames at 640 px are about 110 MB).
    #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub every: u32,
    /// JPEG quality of the reduced images (1-100).
    #[arg(long, default_value_t = 80, value_name = "Q", value_parser = clap::value_parser!(u8).range(1..=100))]
    pub jpeg_quality: u8,
}

pub fn run(args: &ViewArgs) -> Result<()> {
    let ids_path = args.run.join("identities.json");
    anyhow::ensure!(ids_path.is_file(), "{}: not found (--run names the output folder of `mvassoc associate`)", ids_path.display());
    let mut ids = Identities::read(&ids_path)?;
    let record = RunRecord::read(&args.run)?;
    let mut notes = Vec::new();
    let dataset = match (&args.dataset, &record) {
        (Some(d), _) => Some(DatasetArgs { dataset: d.clone(), dataset_kind: None, calibration: args.calibration.clone() }.open()?),
        (None, Some(r)) if r.dataset.is_dir() => {
            Some(DatasetArgs { dataset: r.dataset.clone(), dataset_kind: None, calibration: r.calibration.clone() }.open().with_context(|| format!("the dataset named by {}", args.run.join("run.json").display()))?)
        }
        (None, Some(r)) => {
            notes.push(format!("The dataset the run names, {}, is not there: no images, map or ground truth (give --dataset).", r.dataset.display()));
            None
        }
        (None, None) => None,
    };
    if args.every > 1 {
        let n = ids.frames.len();
        ids.frames = std::mem::take(&mut ids.frames).into_iter().step_by(args.every as usize).collect();
        notes.push(format!("One frame in {} of the run: {} of {n} frames.", args.every, ids.frames.len()));
    }
    let metrics = read_metrics(&args.run)?;
    let out = args.out.clone().unwrap_or_else(|| args.run.clone());
    let opts = ViewerOptions {
        title: format!("mvassoc viewer: {}", args.run.display()),
        subtitle: match (&record, &dataset) {
            // The dataset as it was opened (as --dataset gives it, else as run.json names it).
            (Some(r), Some(d)) => describe(&RunRecord { dataset: d.root.clone(), ..r.clone() }),
            (Some(r), None) => describe(r),
            (None, _) => format!("The run in {} (it has no run.json: an earlier version wrote it).", args.run.display()),
        },
        image_width: args.image_width,
        jpeg_quality: args.jpeg_quality,
        notes,
        metrics,
    };
    let n = if dataset.as_ref().is_some_and(|d| d.has_images) { ids.frames.len() * ids.cameras.len() } else { 0 };
    let bar = crate::progress::bar(n as u64, "reduced images");
    let s = build_viewer(&ids, dataset.as_ref(), &opts, &out, &|| bar.inc(1))?;
    bar.finish_and_clear();
    for n in &s.notes {
        eprintln!("note: {n}");
    }
    println!(
        "{}: {} frames, {} boxes, {} images, ground truth {}, {:.1} MB",
        s.page.display(),
        s.frames,
        s.boxes,
        s.images,
        if s.truth { "yes" } else { "no" },
        s.bytes as f64 / 1e6
    );
    Ok(())
}

/// One line on what the run was.
pub fn describe(r: &RunRecord) -> String {
    let boxes = r.boxes.as_ref().map_or("the annotation boxes".to_string(), |b| format!("the boxes of {}", b.display()));
    format!(
        "{} on {}, cameras {}, {}, method {}.",
        r.tool,
        r.dataset.display(),
        r.cameras.iter().map(|c| format!("C{c}")).collect::<Vec<_>>().join(" "),
        boxes,
        r.method
    )
}

/// metrics.json of the run, when there (a broken one is an error naming it).
pub fn read_metrics(run: &Path) -> Result<Option<serde_json::Value>> {
    let p = run.join("metrics.json");
    if !p.is_file() {
        return Ok(None);
    }
    let text = mvassoc_datasets::io::read_text(&p)?;
    serde_json::from_str(&text).map(Some).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
}
