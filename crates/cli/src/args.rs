//! Argument groups shared by several subcommands, declared once: what a run
//! is over (`RunArgs`), the paper's method parameters (`BayesArgs`), the
//! ground model (`GroundArgs`) and the method itself (`MethodArg`).

use crate::common::{parse_pairs, DatasetArgs};
use crate::matcher_args::MatcherArgs;
use anyhow::Result;
use mvassoc_assoc::ground::GroundModel;
use mvassoc_geometry::ImageSize;
use mvassoc_pipeline::cache::CorrespondenceCache;
use mvassoc_pipeline::matching::MatchingOptions;
use mvassoc_pipeline::method::{GroundKind, GroundSettings, Method};
use mvassoc_pipeline::run::{prepare, Prepared, RunSpec};
use std::path::PathBuf;

/// An association method as the command line names it.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum MethodArg {
    /// The paper's Bayesian metric on one frame (docs/METHOD.md §1.7).
    M4,
    /// M4's masses summed over ±K frames along per-view IoU tracklets.
    M5,
    /// Ground-plane association from the calibration alone (no images, no
    /// matcher): foot points transferred by the pair's ground homography,
    /// judged against an uncertainty that grows with the person's distance,
    /// with an explicit "unmatched" option; the homography is refined from
    /// the frames unless --no-refine. `--ground-model fixed` gives the old
    /// fixed-scale G = exp(-d²/2s²) with the tau gate instead.
    Geometric,
    /// M4 x G (fixed-scale G), the paper-style product.
    #[value(name = "m4+geometric")]
    M4Geometric,
    /// M5 x G (fixed-scale G), the paper-style product.
    #[value(name = "m5+geometric")]
    M5Geometric,
    /// Recommended: the robust geometry plus M5's correspondence evidence,
    /// weighted per pair by how well the evidence agrees with geometry. A
    /// pair with no correspondences is still associated by geometry.
    Fused,
}

impl From<MethodArg> for Method {
    fn from(m: MethodArg) -> Self {
        match m {
            MethodArg::M4 => Method::M4,
            MethodArg::M5 => Method::M5,
            MethodArg::Geometric => Method::Geometric,
            MethodArg::M4Geometric => Method::M4Geometric,
            MethodArg::M5Geometric => Method::M5Geometric,
            MethodArg::Fused => Method::Fused,
        }
    }
}

/// `--pairs`: which camera pairs a run is over (checked against the
/// dataset's cameras once it is open).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PairsArg {
    /// The paper's eight pairs.
    Paper,
    /// Every pair of cameras.
    All,
    /// A list of 1-based pairs.
    List(Vec<(usize, usize)>),
}

impl std::str::FromStr for PairsArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "paper" => Ok(PairsArg::Paper),
            "all" => Ok(PairsArg::All),
            list => list
                .split(',')
                .map(|p| crate::common::parse_pair(&p.replace(':', "-")))
                .collect::<Result<Vec<_>, _>>()
                .map(PairsArg::List)
                .map_err(|e| format!("{e} (use 'paper', 'all' or e.g. 1-4,1-6)")),
        }
    }
}

impl PairsArg {
    /// The pairs as the library takes them, checked against the dataset.
    pub fn resolve(&self, num_cameras: usize) -> Result<Vec<(mvassoc_datasets::CameraIndex, mvassoc_datasets::CameraIndex)>> {
        let spec = match self {
            PairsArg::Paper => "paper".to_string(),
            PairsArg::All => "all".to_string(),
            PairsArg::List(v) => v.iter().map(|(a, b)| format!("{a}-{b}")).collect::<Vec<_>>().join(","),
        };
        parse_pairs(&spec, num_cameras)
    }
}

/// The robust ground model and its refinement.
#[derive(clap::Args, Debug, Clone)]
pub struct GroundArgs {
    /// Ground model of `geometric`: `robust` (uncertainty-aware, refined,
    /// with an unmatched option) or `fixed` (the fixed-scale G, for comparison).
    #[arg(long, value_enum, default_value_t = GroundModelArg::Robust)]
    pub ground_model: GroundModelArg,
    /// Ray-direction uncertainty of each view, degrees (calibration rotation
    /// error and foot placement; turned into pixels by the focal length).
    #[arg(long, default_value_t = GroundModel::default().angle_deg, value_name = "DEG")]
    pub ground_angle_deg: f64,
    /// Uncertainty proportional to the person's image height, as a fraction
    /// of it (foot placement in the box, body size, camera-centre error).
    #[arg(long, default_value_t = GroundModel::default().relative, value_name = "FRACTION")]
    pub ground_relative: f64,
    /// Gate in standard deviations: farther pairs are never associated.
    #[arg(long, default_value_t = GroundModel::default().gate, value_name = "G")]
    pub ground_gate: f64,
    /// Keep the calibration's ground homography instead of re-estimating it
    /// from the frames (refinement is on by default for every method that uses
    /// the robust geometry).
    #[arg(long)]
    pub no_refine: bool,
}

/// `--ground-model`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum GroundModelArg {
    /// Uncertainty-aware transfer, self-refined, with an unmatched option.
    Robust,
    /// The fixed-scale G on ground distances with the tau gate.
    Fixed,
}

impl Default for GroundArgs {
    /// The command line's defaults.
    fn default() -> Self {
        let m = GroundModel::default();
        Self {
            ground_model: GroundModelArg::Robust,
            ground_angle_deg: m.angle_deg,
            ground_relative: m.relative,
            ground_gate: m.gate,
            no_refine: false,
        }
    }
}

impl GroundArgs {
    /// The settings the library takes, validated.
    pub fn settings(&self) -> Result<GroundSettings> {
        let model = GroundModel { angle_deg: self.ground_angle_deg, relative: self.ground_relative, gate: self.ground_gate };
        model.validate().map_err(anyhow::Error::msg)?;
        Ok(GroundSettings { model, refine: !self.no_refine, ..GroundSettings::default() })
    }
    /// Which ground model `geometric` uses.
    pub fn kind(&self) -> GroundKind {
        match self.ground_model {
            GroundModelArg::Robust => GroundKind::Robust,
            GroundModelArg::Fixed => GroundKind::Fixed,
        }
    }
}

/// The paper's parameters that every run shares (the sweep varies theta and
/// sigma itself).
#[derive(clap::Args, Debug, Clone)]
pub struct BayesArgs {
    /// Dirichlet prior mass alpha of M4/M5 (docs/METHOD.md §1.7).
    #[arg(long, default_value_t = 1.0)]
    pub alpha: f64,
    /// Assignment gate of the paper's methods and the fixed-scale G: assigned
    /// pairs with affinity below tau are dropped.
    #[arg(long, default_value_t = 0.05, value_name = "T")]
    pub tau: f64,
    /// M5 window K: annotated frames on either side (also fused's evidence).
    #[arg(long, default_value_t = 2, value_name = "K")]
    pub window: usize,
    /// Ground distance scale s of the fixed-scale G, centimetres.
    #[arg(long, default_value_t = 50.0, value_name = "S")]
    pub ground_sigma_cm: f64,
}

impl BayesArgs {
    /// The library configuration at the paper's default theta and sigma.
    pub fn config(&self, run: &RunArgs) -> mvassoc_pipeline::method::Config {
        mvassoc_pipeline::method::Config {
            alpha: self.alpha,
            tau: self.tau,
            window: self.window,
            ground_sigma_cm: self.ground_sigma_cm,
            ground_kind: run.ground.kind(),
            ..Default::default()
        }
    }
}

/// One value of each of the two parameters the sweep varies, for the commands that run one
/// configuration (`eval`, `associate`, `robustness`).
#[derive(clap::Args, Debug, Clone)]
pub struct ThetaSigmaArgs {
    /// Confidence threshold theta of the correspondence-based methods (M4, M5, fused):
    /// correspondences below it are dropped.
    #[arg(long, default_value_t = 0.0)]
    pub theta: f64,
    /// Distance coefficient sigma (working pixels) of the confidence refactoring of the
    /// correspondence-based methods; 0 = no refactoring.
    #[arg(long, default_value_t = 10.0)]
    pub sigma: f64,
}

impl ThetaSigmaArgs {
    /// The library configuration: these two, `bayes`'s and `run`'s ground model.
    pub fn config(&self, bayes: &BayesArgs, run: &RunArgs) -> mvassoc_pipeline::method::Config {
        mvassoc_pipeline::method::Config { theta: self.theta, sigma: self.sigma, ..bayes.config(run) }
    }
}

/// The run options shared by `eval`, `sweep`, `robustness` and `demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Camera pairs: `paper` (the paper's eight), `all`, or a list like
    /// 1-4,1-6. Default: `paper`; for `associate`, every pair of its cameras
    /// whose views overlap on the ground.
    #[arg(long, value_name = "PAIRS")]
    pub pairs: Option<PairsArg>,
    /// Frames: `A-B` (ids A to B inclusive), `0,5,10`, or `first:N`. All when omitted.
    #[arg(long, value_name = "RANGE")]
    pub frames: Option<String>,
    /// Working resolution: frames, intrinsics and boxes are scaled to it.
    #[arg(long, default_value = "1280x720", value_name = "WxH")]
    pub size: ImageSize,
    /// Height of the plane of the homography and overlap masks, centimetres.
    #[arg(long, default_value_t = 100.0, value_name = "CM", allow_hyphen_values = true)]
    pub plane_height_cm: f64,
    #[command(flatten)]
    pub matcher: MatcherArgs,
    #[command(flatten)]
    pub ground: GroundArgs,
    /// Associate detector boxes instead of the annotations' boxes: a folder
    /// with one MOTChallenge file per camera, C1.txt ... (lines
    /// frame,id,x,y,w,h,conf,...: top-left corner and size in native pixels,
    /// frame = the annotation frame number), or `<frame>.json` files in the
    /// annotation layout. The annotations then only score the result: a
    /// detection is a person when its IoU with that person's box is >= 0.5.
    #[arg(long, value_name = "DIR")]
    pub boxes: Option<PathBuf>,
    /// With --boxes: drop detections whose confidence is below C.
    #[arg(long, default_value_t = 0.0, value_name = "C", requires = "boxes")]
    pub min_conf: f64,
    /// Detect the boxes from the frames with a published person detector
    /// (as `mvassoc detect --tiles auto --min-conf 0.3`) instead of taking the
    /// annotations' or --boxes; the detections are cached beside the
    /// correspondences, keyed by the images, the model and the settings.
    #[arg(long, value_enum, value_name = "DETECTOR", conflicts_with = "boxes")]
    pub detect: Option<crate::cmd_detect::DetectorArg>,
    /// Correspondence cache folder (default: $MVASSOC_CACHE_DIR, else the XDG cache).
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
    /// Match again and store nothing.
    #[arg(long)]
    pub no_cache: bool,
    /// Workers to hand the matching to (set by `associate --nats`).
    #[arg(skip)]
    pub remote: Option<std::sync::Arc<dyn mvassoc_pipeline::remote::RemoteMatcher>>,
}

impl RunArgs {
    /// Opens the dataset, resolves pairs and frames, loads the matcher when
    /// needed, and prepares every pair (matching with a progress bar).
    pub fn prepare(&self, needs_matches: bool) -> Result<(mvassoc_datasets::Dataset, Prepared)> {
        let ds = self.dataset.open()?;
        self.prepare_on(&ds, needs_matches, None).map(|p| (ds, p))
    }

    /// [`Self::prepare`] on an open dataset, optionally with a loaded matcher.
    pub fn prepare_on(
        &self,
        ds: &mvassoc_datasets::Dataset,
        needs_matches: bool,
        matcher: Option<&dyn mvassoc_matchers::Matcher>,
    ) -> Result<Prepared> {
        let pairs = self.pairs.clone().unwrap_or(PairsArg::Paper).resolve(ds.num_cameras())?;
        self.prepare_pairs(ds, pairs, needs_matches, matcher)
    }

    /// [`Self::prepare_on`] over the given pairs instead of `--pairs`.
    pub fn prepare_pairs(
        &self,
        ds: &mvassoc_datasets::Dataset,
        pairs: Vec<(mvassoc_datasets::CameraIndex, mvassoc_datasets::CameraIndex)>,
        needs_matches: bool,
        matcher: Option<&dyn mvassoc_matchers::Matcher>,
    ) -> Result<Prepared> {
        anyhow::ensure!(self.plane_height_cm.is_finite(), "--plane-height-cm {} is not a number", self.plane_height_cm);
        let frames = crate::common::selected_frames(ds, self.frames.as_deref())?;
        let ground = self.ground.settings()?;
        anyhow::ensure!(self.min_conf.is_finite(), "--min-conf {} is not a number", self.min_conf);
        let detected = match self.detect {
            Some(d) => {
                let cache = self.cache_dir.clone().unwrap_or_else(CorrespondenceCache::default_dir);
                Some(crate::cmd_detect::cached_detections(ds, &frames, d, &cache, self.matcher.models_dir.as_deref())?)
            }
            None => None,
        };
        let (detections, sources) = match detected.as_ref().or(self.boxes.as_ref()) {
            Some(dir) => {
                let d = mvassoc_datasets::Detections::read_dir(dir, ds.num_cameras(), self.min_conf)?;
                let unknown = d.frames_not_in(&ds.frames);
                if unknown > 0 {
                    eprintln!("note: {}: {unknown} frames with detections have no annotation and are ignored", dir.display());
                }
                let sources = d.read_simulated_sources(dir, self.min_conf)?;
                (Some(d), sources)
            }
            None => (None, None),
        };
        let loaded = if needs_matches && matcher.is_none() { Some(self.matcher.load()?) } else { None };
        let matcher = if needs_matches { matcher.or(loaded.as_deref()) } else { None };
        let cache = (!self.no_cache)
            .then(|| CorrespondenceCache::new(self.cache_dir.clone().unwrap_or_else(CorrespondenceCache::default_dir)));
        let spec = RunSpec {
            dataset: ds,
            pairs,
            frames,
            size: self.size,
            plane_height_cm: self.plane_height_cm,
            matcher,
            matching: MatchingOptions { size: self.size, cache, remote: self.remote.clone() },
            ground,
            detections: detections.as_ref(),
            detection_sources: sources.as_ref(),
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
        Ok(prepared)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_pairs_arguments() {
        assert_eq!("paper".parse::<PairsArg>(), Ok(PairsArg::Paper));
        assert_eq!("1-4,2:3".parse::<PairsArg>(), Ok(PairsArg::List(vec![(1, 4), (2, 3)])));
        assert!("1-1".parse::<PairsArg>().unwrap_err().contains("same camera"));
        assert!(PairsArg::List(vec![(1, 9)]).resolve(7).unwrap_err().to_string().contains("camera 9 does not exist"));
        assert_eq!(PairsArg::All.resolve(7).unwrap().len(), 21);
    }
}

/// How identities are carried over time on the ground (`associate`, `serve`).
#[derive(clap::Args, Debug, Clone)]
pub struct TrackArgs {
    /// Tracking: gate around a person's predicted ground position, centimetres.
    #[arg(long, default_value_t = 75.0, value_name = "CM", allow_hyphen_values = true)]
    pub track_gate_cm: f64,
    /// Tracking: how far a person may walk per frame of the run, centimetres.
    #[arg(long, default_value_t = 100.0, value_name = "CM", allow_hyphen_values = true)]
    pub track_speed_cm: f64,
    /// Tracking: frames a person may be unseen and keep its id.
    #[arg(long, default_value_t = 10, value_name = "FRAMES")]
    pub track_window: usize,
}

impl TrackArgs {
    /// Rejects what the tracker cannot take (one line, naming the flag).
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [("--track-gate-cm", self.track_gate_cm), ("--track-speed-cm", self.track_speed_cm)] {
            anyhow::ensure!(v.is_finite() && v > 0.0, "{name} {v} must be a positive number");
        }
        Ok(())
    }

    /// The tracker's options in the dataset's world unit.
    pub fn options(&self, desc: &mvassoc_datasets::DatasetDescription) -> mvassoc_assoc::global_tracking::TrackerOptions {
        mvassoc_assoc::global_tracking::TrackerOptions { gate: desc.cm(self.track_gate_cm), speed: desc.cm(self.track_speed_cm), window: self.track_window }
    }
}
