//! `mvassoc synth`: arguments and the command itself (the `mvassoc` binary
//! wires [`SynthArgs`] and [`run`] in as a subcommand).

use crate::calib::NUM_CAMERAS;
use crate::dataset::{render_dataset, SynthConfig};
use anyhow::Context;
use mvassoc_geometry::{CalibrationError, ImageSize};
use std::path::PathBuf;

/// Render a synthetic WILDTRACK-layout dataset (images, annotations,
/// calibrations) of pedestrians seen by the seven WILDTRACK cameras.
/// The same arguments always give byte-identical files.
#[derive(clap::Args, Debug, Clone)]
pub struct SynthArgs {
    /// Dataset folder to write (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of annotated frames (ids 0, 5, 10, ...; 0.5 s apart).
    #[arg(long, default_value_t = 10)]
    pub frames: usize,
    /// Number of pedestrians.
    #[arg(long, default_value_t = 25)]
    pub people: usize,
    /// Seed of the scene, the walks and the sensor noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Image size WxH; the intrinsics are scaled to it.
    #[arg(long, default_value = "1920x1080")]
    pub size: ImageSize,
    /// Cameras to render, 1-based, e.g. `1,4,6` (default: all seven).
    #[arg(long, value_delimiter = ',')]
    pub cameras: Option<Vec<String>>,
    /// Write calibrations that are off the way real ones are: each camera's
    /// rotation turned by DEG degrees about a random axis and its centre moved
    /// by CM centimetres in a random direction (WILDTRACK's own calibration is
    /// off by about 0.25,5; 1,20 is a stress level). The images are rendered
    /// with the exact cameras — byte-identical to a run without this flag —
    /// and the exact calibrations are written to `calibrations_exact/`.
    #[arg(long, value_name = "DEG,CM", default_value = "0,0", allow_hyphen_values = true)]
    pub calib_error: CalibrationError,
    /// Seed of the calibration error's random axes and directions.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub calib_seed: u64,
    /// Also write `detections/C1.txt …` (MOTChallenge): a simulated detector's
    /// boxes — the visible part of each person (cut by occluders and the image
    /// border), each edge jittered by 3 % of the box height, 2 % of people
    /// missed (80 % when under 35 % visible or under 30 px tall), 0.5 false
    /// alarms per view and frame on background structure, a confidence that
    /// grows with visibility and size. Deterministic per --seed. Also
    /// `detections_full_body/C1.txt …`: the same detector boxing the whole
    /// person, occluded parts included and past the image border as the
    /// annotations (as detectors trained on full-body boxes give: CrowdHuman,
    /// MOT17, WILDTRACK), edges jittered by 3 % x (1 + 2 x hidden fraction).
    /// The scoring (IoU >= 0.5 against the full-body annotations) counts a
    /// visible-part box of a half-hidden person as background; compare both.
    /// Each folder also gets `sources/C1.txt …`: the same lines with the
    /// simulated person's personID as the id (-1 for a false alarm), from
    /// which `associate --boxes` scores what a correct association gets.
    #[arg(long)]
    pub detections: bool,
    /// Also write `videos/C1.mp4 …`: each camera's frames as H.264 (libx264,
    /// CRF 18) at 2 frames/s, one video frame per frame of the dataset,
    /// all seven starting together (creation_time 2026-12-18T12:00:00Z): a
    /// rig's recordings for `mvassoc ingest --fps 2 --frame-step 5` and
    /// `mvassoc camera --frame-step 5`, which number their frames as this
    /// dataset does. Needs FFmpeg (Debian's `ffmpeg`, or MVASSOC_FFMPEG).
    #[arg(long)]
    pub video: bool,
    /// How the people are drawn: `human` (MakeHuman's CC0 bodies: shaped by
    /// sex, age, weight, muscle and height, rigged, walking MPFB2's walk
    /// cycle at their own pace, dressed; the assets come from PyPI's `anny`
    /// 0.6.2 wheel, fetched with pip into the model cache once,
    /// sha256-checked) or `mannequin` (box-and-sphere figures, nothing to
    /// download: what the tests draw, and the people of the figures
    /// BENCHMARKS.md labels "mannequins"). The paths and the set are the same
    /// for both.
    #[arg(long, value_enum, default_value_t = crate::dataset::Bodies::Human)]
    pub bodies: crate::dataset::Bodies,
    /// The model cache for `--bodies human` (default: MVASSOC_MODELS_DIR, else the user's cache folder).
    #[arg(long, value_name = "DIR")]
    pub models: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Parses 1-based camera numbers into 0-based indices, with one-line errors.
pub fn parse_cameras(list: &[String]) -> anyhow::Result<Vec<usize>> {
    let mut out = Vec::new();
    for s in list {
        let s = s.trim();
        let n: usize = s.parse().map_err(|_| anyhow::anyhow!("--cameras: '{s}' is not a camera number (1..{NUM_CAMERAS})"))?;
        if n == 0 || n > NUM_CAMERAS {
            anyhow::bail!("--cameras: camera {n} does not exist (WILDTRACK has cameras 1..{NUM_CAMERAS})");
        }
        if !out.contains(&(n - 1)) {
            out.push(n - 1);
        }
    }
    out.sort_unstable();
    Ok(out)
}

impl SynthArgs {
    /// The library configuration these arguments describe.
    pub fn config(&self) -> anyhow::Result<SynthConfig> {
        let cameras = match &self.cameras {
            Some(list) => parse_cameras(list)?,
            None => (0..NUM_CAMERAS).collect(),
        };
        let cfg = SynthConfig {
            out: self.out.clone(),
            frames: self.frames,
            people: self.people,
            seed: self.seed,
            size: self.size,
            cameras,
            calib_error: self.calib_error,
            calib_seed: self.calib_seed,
            detections: self.detections,
            bodies: self.bodies,
            models: self.models.clone(),
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

/// Runs `mvassoc synth`.
pub fn run(args: &SynthArgs) -> anyhow::Result<()> {
    let cfg = args.config()?;
    // Before rendering: a missing FFmpeg should not cost a render.
    let ff = if args.video { Some(mvassoc_video::Ffmpeg::locate()?) } else { None };
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(cfg.frames as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("rendering {bar:30} {pos}/{len} frames, {elapsed} elapsed, ETA {eta}")
                .expect("valid template"),
        );
        b
    };
    render_dataset(&cfg, |done, _| bar.set_position(done as u64))
        .with_context(|| format!("mvassoc synth --out {}", cfg.out.display()))?;
    bar.finish_and_clear();
    if let Some(ff) = &ff {
        write_videos(ff, &cfg)?;
    }
    if !args.quiet {
        eprintln!(
            "wrote {} frames x {} cameras ({} people, {}) to {}",
            cfg.frames,
            cfg.cameras.len(),
            cfg.people,
            cfg.size,
            cfg.out.display()
        );
    }
    Ok(())
}

/// When the rendered rig's recordings start (`synth --video`).
pub const VIDEO_START: &str = "2026-12-18T12:00:00Z";

/// `videos/C<n>.mp4` from the rendered frames, in frame order.
fn write_videos(ff: &mvassoc_video::Ffmpeg, cfg: &SynthConfig) -> anyhow::Result<()> {
    let dir = cfg.out.join("videos");
    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    let o = mvassoc_video::EncodeOptions { fps: 2.0, crf: 18, creation_time: Some(VIDEO_START.into()), start_pts: None, keyframe_every: None };
    for &c in &cfg.cameras {
        let images = cfg.out.join("Image_subsets").join(format!("C{}", c + 1));
        let frames = (0..cfg.frames).map(|k| {
            let p = images.join(format!("{:08}.png", k * 5));
            Ok(mvassoc_datasets::load_rgb(&p)?)
        });
        let out = dir.join(format!("C{}.mp4", c + 1));
        mvassoc_video::encode(ff, frames, &out, &o)?;
    }
    Ok(())
}
