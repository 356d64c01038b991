//! `mvassoc`: which person boxes in several calibrated camera views are the
//! same person. A thin binary over the workspace crates: argument parsing,
//! progress and output files live here, the methods in the libraries.

mod args;
mod cmd_associate;
mod cmd_demo;
mod cmd_detect;
mod cmd_eval;
mod cmd_geometry;
mod cmd_live;
mod cmd_sweep;
mod cmd_synth;
mod cmd_video;
mod cmd_view;
mod cmd_match;
mod cmd_models;
mod cmd_robustness;
mod common;
mod matcher_args;
mod progress;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Multi-camera multi-person association (Kathein, Hernandez, Medeiros) and
/// its evaluation on WILDTRACK-layout datasets.
///
/// Cameras are numbered 1..7 (C1..C7) as in the paper. Pixels follow OpenCV
/// (the centre of the top-left pixel is (0, 0)); world points are in the
/// dataset's unit (cm for WILDTRACK).
#[derive(Parser, Debug)]
#[command(name = "mvassoc", version, about, long_about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The main job: render the synthetic dataset and fetch XFeat's weights
    /// if absent, evaluate the paper's eight pairs with every method, run the
    /// sweep and write a report folder with an index.html.
    Demo(cmd_demo::DemoArgs),
    /// Project a world point into a camera; prints `u v` at native resolution.
    Project(cmd_geometry::ProjectArgs),
    /// The paper's homography between two views for the plane Z = h, and its
    /// largest difference to the closed form.
    Homography(cmd_geometry::HomographyArgs),
    /// Evaluate an association method on camera pairs (precision, recall, F1).
    Eval(cmd_eval::EvalArgs),
    /// Render the embedded default dataset: a synthetic WILDTRACK-format
    /// scene (7 real cameras, walking textured people, annotations).
    Synth(cmd_synth::SynthArgs),
    /// The paper's sweep: 48 configurations per pair from cached
    /// correspondences, Table 2 beside the paper's figures, F1 heatmaps.
    Sweep(cmd_sweep::SweepArgs),
    /// How association survives calibration error: perturb the dataset's
    /// calibration at several levels and seeds, evaluate geometric (with and
    /// without refinement), M5 and fused, write the worst and mean F1 and a plot.
    Robustness(cmd_robustness::RobustnessArgs),
    /// All cameras at once: one identity per person across the views of each
    /// frame (consistent around every cycle of cameras), kept over time;
    /// identities.json, MOT files, ground tracks, metrics and figures.
    Associate(cmd_associate::AssociateArgs),
    /// Correspondences between two images with a learned matcher (XFeat, LoFTR, or a
    /// LightGlue over XFeat, ALIKED or DISK features), as JSON.
    Match(cmd_match::MatchArgs),
    /// Pretrained weights: `models fetch xfeat` (or xfeat-lighterglue, aliked-lightglue,
    /// disk-lightglue, centernet) downloads them and prints the path.
    Models(cmd_models::ModelsArgs),
    /// Person boxes from pixels (CenterNet, COCO): MOT files for `--boxes`, or JSON for one image.
    Detect(cmd_detect::DetectArgs),
    Serve(cmd_live::ServeArgs),
    Replay(cmd_live::ReplayArgs),
    LiveStats(cmd_live::LiveStatsArgs),
    Worker(cmd_live::WorkerArgs),
    Ingest(cmd_video::IngestArgs),
    Camera(cmd_video::CameraArgs),
    View(cmd_view::ViewArgs),
}

/// The matchers' stage spans (`tracing`) with their times on stderr when `MVASSOC_TRACE`
/// names a level (`info`: stages, `debug`: and details); off otherwise, at no cost.
fn trace_from_env() {
    use tracing_subscriber::{filter::LevelFilter, fmt::format::FmtSpan};
    let Some(level) = std::env::var("MVASSOC_TRACE").ok().and_then(|v| v.parse::<LevelFilter>().ok()) else {
        return;
    };
    tracing_subscriber::fmt().with_max_level(level).with_span_events(FmtSpan::CLOSE).with_writer(std::io::stderr).init();
}

fn main() -> ExitCode {
    trace_from_env();
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Demo(a) => cmd_demo::run(a),
        Command::Project(a) => cmd_geometry::project(a),
        Command::Homography(a) => cmd_geometry::homography(a),
        Command::Eval(a) => cmd_eval::run(a),
        Command::Sweep(a) => cmd_sweep::run(a),
        Command::Robustness(a) => cmd_robustness::run(a),
        Command::Synth(a) => cmd_synth::run(a),
        Command::Associate(a) => cmd_associate::run(a),
        Command::Match(a) => cmd_match::run(a),
        Command::Models(a) => cmd_models::run(a),
        Command::Detect(a) => cmd_detect::run(a),
        Command::Serve(a) => cmd_live::serve(a),
        Command::Replay(a) => cmd_live::replay(a),
        Command::LiveStats(a) => cmd_live::live_stats(a),
        Command::Worker(a) => cmd_live::worker(a),
        Command::Ingest(a) => cmd_video::ingest(a),
        Command::Camera(a) => cmd_video::camera(a),
        Command::View(a) => cmd_view::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the whole context chain, joined.
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
