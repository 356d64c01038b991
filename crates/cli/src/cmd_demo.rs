//! `mvassoc demo`: the main job on the embedded default. Renders the
//! synthetic dataset if absent, fetches the XFeat weights if absent, runs
//! the paper's eight pairs with M4, M5, geometric, the paper-style products
//! and fused, the 48-configuration sweep, the robustness to calibration
//! error at two levels, and writes a report folder with tables, heatmaps,
//! association figures, the robustness plot and an index.html.

use crate::args::{GroundArgs, PairsArg, RunArgs};
use crate::cmd_eval::draw;
use crate::cmd_sweep::sweep_and_write;
use crate::common::{write_output, DatasetArgs};
use crate::matcher_args::MatcherArgs;
use anyhow::Result;
use mvassoc_assoc::eval::PairResult;
use mvassoc_assoc::report::paper_row;
use mvassoc_pipeline::method::{Config, Method};
use mvassoc_pipeline::sweep::GridRow;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    /// Working folder: the dataset goes to DIR/dataset, the report to DIR/report.
    #[arg(long, default_value = "mvassoc-demo", value_name = "DIR")]
    pub dir: PathBuf,
    /// Use this dataset instead of rendering the synthetic one.
    #[arg(long, value_name = "DIR")]
    pub dataset: Option<PathBuf>,
    /// Frames rendered and evaluated.
    #[arg(long, default_value_t = 10)]
    pub frames: usize,
    /// People in the synthetic scene.
    #[arg(long, default_value_t = 25)]
    pub people: usize,
    /// How the synthetic scene's people are drawn (as `synth --bodies`):
    /// `human` (MakeHuman's bodies; their assets are fetched once into the
    /// model cache), or `mannequin` (nothing to download).
    #[arg(long, value_enum, default_value_t = mvassoc_synth::dataset::Bodies::Human)]
    pub bodies: mvassoc_synth::dataset::Bodies,
    /// Working resolution.
    #[arg(long, default_value = "1280x720", value_name = "WxH")]
    pub size: mvassoc_geometry::ImageSize,
    #[command(flatten)]
    pub matcher: MatcherArgs,
    /// Correspondence cache folder (default: $MVASSOC_CACHE_DIR, else the XDG cache).
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
    /// Leave out the live and video steps (they start a nats-server, and
    /// FFmpeg and seven cameras, when those are installed).
    #[arg(long)]
    pub no_live: bool,
}

pub fn run(args: &DemoArgs) -> Result<()> {
    let t0 = std::time::Instant::now();
    anyhow::ensure!(args.frames > 0, "--frames must be at least 1");
    let dataset = match &args.dataset {
        Some(d) => d.clone(),
        None => {
            let d = args.dir.join("dataset");
            if !d.join("annotations_positions").is_dir() {
                eprintln!("rendering the synthetic dataset into {} ...", d.display());
                let synth = mvassoc_synth::cli::SynthArgs {
                    out: d.clone(),
                    frames: args.frames,
                    people: args.people,
                    seed: 0,
                    size: mvassoc_geometry::ImageSize::new(1920, 1080),
                    cameras: None,
                    calib_error: mvassoc_geometry::CalibrationError::EXACT,
                    calib_seed: 0,
                    detections: true,
                    video: false,
                    bodies: args.bodies,
                    models: args.matcher.models_dir.clone(),
                    quiet: false,
                };
                mvassoc_synth::cli::run(&synth)?;
            }
            d
        }
    };
    let run = RunArgs {
        dataset: DatasetArgs { dataset, dataset_kind: None, calibration: None },
        pairs: Some(PairsArg::Paper),
        frames: Some(format!("first:{}", args.frames)),
        size: args.size,
        plane_height_cm: 100.0,
        matcher: args.matcher.clone(),
        ground: GroundArgs::default(),
        boxes: None,
        min_conf: 0.0,
        detect: None,
        cache_dir: args.cache_dir.clone(),
        no_cache: false,
        remote: None,
    };
    // One matcher for the run, the robustness levels and the detections.
    let ds = run.dataset.open()?;
    let matcher = run.matcher.load()?;
    let prepared = run.prepare_on(&ds, true, Some(matcher.as_ref()))?;
    let report = args.dir.join("report");
    let cfg = Config::default();
    let mut results: Vec<PairResult> = Vec::new();
    for m in Method::ALL {
        results.extend(prepared.pairs.iter().map(|p| p.evaluate(m, &cfg)));
    }
    write_output(&report.join("results.json"), &serde_json::to_string_pretty(&results)?)?;
    let comparison = comparison_markdown(&results, &cfg);
    write_output(&report.join("methods.md"), &comparison)?;
    let title = format!("# Table 2 reproduced on {} ({} frames, {})", ds.root.display(), prepared.annotations.len(), args.matcher_label());
    let (rows, best) = sweep_and_write(&prepared.pairs, &cfg, &report, &title)?;
    let first = prepared.annotations[0].frame.0.to_string();
    let figures = draw(&ds, &prepared, &first, Method::Fused, &cfg, &report.join("figures"))?;
    // How the methods survive calibration error: WILDTRACK's own level and the stress level.
    eprintln!("robustness to calibration error (0.25°, 5 cm and 1°, 20 cm) ...");
    let levels = [
        mvassoc_geometry::CalibrationError { rotation_deg: 0.25, centre_cm: 5.0 },
        mvassoc_geometry::CalibrationError { rotation_deg: 1.0, centre_cm: 20.0 },
    ];
    let mut robustness = crate::cmd_robustness::robustness(&run, &ds, &cfg, &levels, 1, Some(matcher.as_ref()), &report)?;
    // Detector boxes instead of ground truth, when the dataset has them (the
    // synthetic one does: `synth --detections`).
    for (dir, extent) in mvassoc_synth::dataset::DETECTION_DIRS {
        let what = extent.label();
        let det_dir = ds.root.join(dir);
        if !det_dir.join("C1.txt").is_file() {
            continue;
        }
        eprintln!("the same pairs with the simulated detector's {what} boxes ({dir}/) ...");
        let det_run = RunArgs { boxes: Some(det_dir), ..run.clone() };
        let prepared_d = det_run.prepare_on(&ds, true, Some(matcher.as_ref()))?;
        let mut res: Vec<PairResult> = Vec::new();
        for m in [Method::Geometric, Method::Fused] {
            res.extend(prepared_d.pairs.iter().map(|p| p.evaluate(m, &cfg)));
        }
        crate::cmd_eval::attach_detector_scores(&mut res, &prepared_d);
        write_output(&report.join(format!("results_{dir}.json")), &serde_json::to_string_pretty(&res)?)?;
        let md = format!(
            "## With the simulated detector's {what} boxes (DATASET/{dir}, scored against the full-body annotations)\n{}",
            crate::cmd_eval::detections_markdown(&res)
        );
        write_output(&report.join(format!("{dir}.md")), &md)?;
        robustness.push('\n');
        robustness.push_str(&md);
    }
    // All cameras at once: every overlapping pair (21), one identity per person.
    eprintln!("all cameras at once (fused over every overlapping pair) ...");
    let cams: Vec<mvassoc_datasets::CameraIndex> = (0..ds.num_cameras()).map(mvassoc_datasets::CameraIndex).collect();
    let all_pairs = mvassoc_pipeline::associate::overlapping_pairs(&ds, &cams);
    let mut prepared_all = run.prepare_pairs(&ds, all_pairs, true, Some(matcher.as_ref()))?;
    crate::cmd_associate::read_colours(&ds, &mut prepared_all, &run)?;
    let opts = mvassoc_pipeline::associate::AssociateOptions {
        method: Method::Fused,
        cfg,
        tracker: mvassoc_assoc::global_tracking::TrackerOptions::for_units(ds.description.units_per_cm),
        pair_exclusivity: true,
        online: None,
    };
    let first_frame = prepared_all.annotations[0].frame;
    let assoc = crate::cmd_associate::associate_and_write(&ds, &run, &prepared_all, &cams, &opts, &report.join("associate"), &[first_frame])?;
    let assoc_md = mvassoc_pipeline::associate::metrics_markdown(&assoc.metrics);
    eprintln!("the same association with detector boxes (simulated, and CenterNet from the pixels) ...");
    let boxes_md = boxes_step(&ds, &run, &opts, matcher.as_ref(), &assoc.metrics, &report)?;
    write_output(&report.join("boxes.md"), &boxes_md)?;
    let (live_md, video_md) = if args.no_live {
        ("## Live mode\n\nNot run (--no-live).\n".to_string(), String::new())
    } else {
        eprintln!("live mode (replay -> serve through a local nats-server, when there is one) ...");
        let live_md = crate::cmd_live::demo_live_step(&ds, &run)?;
        eprintln!("video in (the frames as recordings -> seven cameras -> serve, when FFmpeg and nats-server are there) ...");
        (live_md, crate::cmd_video::demo_video_step(&ds, &run, &args.dir)?)
    };
    write_output(&report.join("live.md"), &live_md)?;
    write_output(&report.join("video.md"), &video_md)?;
    eprintln!("the interactive viewer (report/viewer.html) ...");
    let record = crate::cmd_associate::run_record(&run, opts.method, &cams);
    let viewer = viewer_step(&ds, &assoc, &record, &report)?;
    let min_confidence = prepared.pairs.iter().flat_map(|p| &p.matches).flat_map(|m| m.confidence.iter().copied()).reduce(f32::min);
    let inputs = IndexInputs {
        args,
        ds: &ds,
        frames: prepared.annotations.len(),
        results: &results,
        rows: &rows,
        best: &best,
        assoc: &assoc.metrics,
        figures: &figures,
        mosaic_frame: first_frame.0,
        min_confidence,
        viewer: &viewer,
    };
    write_output(&report.join("index.html"), &index_page(&inputs, &report)?.html())?;
    println!("{}", std::fs::read_to_string(report.join("table2.md"))?);
    println!("{comparison}");
    println!("{robustness}");
    println!("{assoc_md}");
    println!("{boxes_md}");
    println!("{live_md}");
    println!("{video_md}");
    println!("report: {}", report.join("index.html").display());
    eprintln!("demo finished in {:.0} s", t0.elapsed().as_secs_f64());
    Ok(())
}

/// The viewer of the all-camera association (report/viewer.html), from the
/// association in memory and the record `associate_and_write` wrote of it.
fn viewer_step(ds: &mvassoc_datasets::Dataset, assoc: &mvassoc_pipeline::associate::Association, record: &mvassoc_report::RunRecord, report: &Path) -> Result<mvassoc_report::ViewerSummary> {
    let ids = &assoc.identities;
    let opts = mvassoc_report::ViewerOptions {
        title: format!("mvassoc viewer: the demo on {}", ds.root.display()),
        subtitle: crate::cmd_view::describe(record),
        metrics: Some(serde_json::to_value(&assoc.metrics)?),
        ..Default::default()
    };
    let bar = crate::progress::bar((ids.frames.len() * ids.cameras.len()) as u64, "viewer");
    let v = mvassoc_report::build_viewer(ids, Some(ds), &opts, report, &|| bar.inc(1))?;
    bar.finish_and_clear();
    Ok(v)
}

/// One row of the box sources' table.
#[derive(serde::Serialize)]
struct BoxesRow {
    boxes: String,
    /// The detector against the annotations, pooled over the views (`None`: the annotations).
    detector: Option<mvassoc_assoc::counts::Scores>,
    association_f1: f64,
    end_to_end_f1: Option<f64>,
    idf1: f64,
    id_switches: u64,
}

/// The all-camera association of the demo with each box source: the
/// annotations, the simulated detector's boxes (when the dataset has them)
/// and CenterNet's, detected from the frames (when its model can be had; the
/// report says why not otherwise). For CenterNet also its recall and
/// precision per view and by box height. Writes `boxes.json`; returns Markdown.
fn boxes_step(
    ds: &mvassoc_datasets::Dataset,
    run: &RunArgs,
    opts: &mvassoc_pipeline::associate::AssociateOptions,
    matcher: &dyn mvassoc_matchers::Matcher,
    annotations: &mvassoc_pipeline::associate::AssociationMetrics,
    report: &Path,
) -> Result<String> {
    use crate::cmd_detect::DetectorArg;
    let cams: Vec<mvassoc_datasets::CameraIndex> = (0..ds.num_cameras()).map(mvassoc_datasets::CameraIndex).collect();
    let row = |boxes: &str, m: &mvassoc_pipeline::associate::AssociationMetrics| BoxesRow {
        boxes: boxes.into(),
        detector: m.detector_pooled,
        association_f1: m.multiview.pooled.f1,
        end_to_end_f1: m.multiview.pooled_end_to_end.map(|s| s.f1),
        idf1: m.idf1,
        id_switches: m.id_switches,
    };
    let mut rows = vec![row("annotations", annotations)];
    let mut sources: Vec<(String, PathBuf)> = Vec::new();
    for (dir, extent) in mvassoc_synth::dataset::DETECTION_DIRS {
        if ds.root.join(dir).join("C1.txt").is_file() {
            sources.push((format!("simulated detector, {} ({dir}/)", extent.label()), ds.root.join(dir)));
        }
    }
    let frames = crate::common::selected_frames(ds, run.frames.as_deref())?;
    let cache = run.cache_dir.clone().unwrap_or_else(mvassoc_pipeline::cache::CorrespondenceCache::default_dir);
    let centernet = "CenterNet-MobileNetV3 from the pixels (tiles auto, > 0.3)";
    let mut missing = None;
    match crate::cmd_detect::cached_detections(ds, &frames, DetectorArg::Centernet, &cache, run.matcher.models_dir.as_deref()) {
        Ok(dir) => sources.push((centernet.into(), dir)),
        Err(e) => missing = Some(format!("{e:#}")),
    }
    let mut detector_md = String::new();
    let mut by_height_json = serde_json::Value::Null;
    for (label, dir) in &sources {
        let r = RunArgs { boxes: Some(dir.clone()), ..run.clone() };
        let all_pairs = mvassoc_pipeline::associate::overlapping_pairs(ds, &cams);
        let mut prepared = r.prepare_pairs(ds, all_pairs, true, Some(matcher))?;
        crate::cmd_associate::read_colours(ds, &mut prepared, &r)?;
        let a = mvassoc_pipeline::associate::associate(ds, &prepared, &cams, opts)?;
        rows.push(row(label, &a.metrics));
        if label == centernet {
            let (md, json) = detector_tables(&prepared, &a.metrics, ds.num_cameras());
            detector_md = md;
            by_height_json = json;
        }
    }
    write_output(
        &report.join("boxes.json"),
        &serde_json::to_string_pretty(&serde_json::json!({"rows": rows, "centernet_by_height": by_height_json, "centernet_missing": missing}))?,
    )?;
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.2}", 100.0 * v));
    let mut s = format!(
        "## Whose boxes: the all-camera association ({}) with annotation and detector boxes\n\n| boxes | detector recall % | detector precision % | detector F1 % (IDF1's bound) | association F1 % (pooled) | end-to-end F1 % | IDF1 % | ID switches |\n|---|---|---|---|---|---|---|---|\n",
        opts.method
    );
    for r in &rows {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.2} | {} | {:.2} | {} |",
            r.boxes,
            pct(r.detector.map(|d| d.recall)),
            pct(r.detector.map(|d| d.precision)),
            pct(r.detector.map(|d| d.f1)),
            100.0 * r.association_f1,
            pct(r.end_to_end_f1),
            100.0 * r.idf1,
            r.id_switches
        );
    }
    match missing {
        Some(e) => {
            let _ = writeln!(s, "\nCenterNet was not run: {e} (`mvassoc models fetch centernet` gets it with npm).");
        }
        None => s.push_str(&detector_md),
    }
    Ok(s)
}

/// CenterNet's recall and precision per view and by box height (IoU ≥ 0.5
/// against the annotations, matched as §5.2), as Markdown and JSON.
fn detector_tables(prepared: &mvassoc_pipeline::run::Prepared, m: &mvassoc_pipeline::associate::AssociationMetrics, n: usize) -> (String, serde_json::Value) {
    use mvassoc_assoc::detection::by_height;
    let mut s = String::from("\n### CenterNet per view (IoU ≥ 0.5 against the annotations)\n\n| view | recall % | precision % | F1 % |\n|---|---|---|---|\n");
    for d in m.detector.iter().flatten() {
        let _ = writeln!(s, "| C{} | {:.2} | {:.2} | {:.2} |", d.camera, 100.0 * d.scores.recall, 100.0 * d.scores.precision, 100.0 * d.scores.f1);
    }
    let Some(truth) = &prepared.ground_truth else { return (s, serde_json::Value::Null) };
    let mut views = Vec::new();
    for c in 0..n {
        let c = mvassoc_datasets::CameraIndex(c);
        let frames: Vec<(Vec<mvassoc_geometry::PixelBox>, Vec<mvassoc_geometry::PixelBox>)> = truth
            .iter()
            .zip(&prepared.annotations)
            .map(|(t, d)| (t.boxes_in(c).into_iter().map(|x| x.1).collect(), d.boxes_in(c).into_iter().map(|x| x.1).collect()))
            .collect();
        views.push(by_height(frames.iter().map(|(t, d)| (t.as_slice(), d.as_slice()))));
    }
    let mut pooled = views.first().cloned().unwrap_or_default();
    for v in views.iter().skip(1) {
        for (p, b) in pooled.iter_mut().zip(v) {
            p.truth += b.truth;
            p.found += b.found;
            p.detections += b.detections;
            p.matched += b.matched;
        }
    }
    s.push_str("\n### CenterNet by box height, all views (recall by the annotated box's height, precision by the detection's)\n\n| height px | annotated | recall % | detections | precision % |\n|---|---|---|---|---|\n");
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.1}", 100.0 * v));
    for b in &pooled {
        let range = if b.to_px.is_finite() { format!("{}-{}", b.from_px, b.to_px) } else { format!(">= {}", b.from_px) };
        let _ = writeln!(s, "| {range} | {} | {} | {} | {} |", b.truth, pct(b.recall()), b.detections, pct(b.precision()));
    }
    let json = serde_json::json!({"pooled": pooled, "per_view": views});
    (s, json)
}

impl DemoArgs {
    /// The matcher as the command line names it (e.g. `xfeat-lighterglue`).
    fn matcher_label(&self) -> String {
        use clap::ValueEnum;
        self.matcher.matcher.to_possible_value().map_or_else(|| format!("{:?}", self.matcher.matcher), |v| v.get_name().to_string())
    }
}

/// F1 per pair and method at the default configuration, with the paper's best.
fn comparison_markdown(results: &[PairResult], cfg: &Config) -> String {
    let mut s = format!(
        "## Methods at the default configuration (theta {}, sigma {}, alpha {}, tau {}, K {}, s {} cm): F1 %\n\n| pair | paper (best) |",
        cfg.theta, cfg.sigma, cfg.alpha, cfg.tau, cfg.window, cfg.ground_sigma_cm
    );
    for m in Method::ALL {
        let _ = write!(s, " {m} |");
    }
    s.push_str("\n|---|---|");
    s.push_str(&"---|".repeat(Method::ALL.len()));
    s.push('\n');
    let mut pairs: Vec<mvassoc_assoc::eval::CameraPair> = Vec::new();
    for r in results {
        if !pairs.contains(&r.pair) {
            pairs.push(r.pair);
        }
    }
    for p in pairs {
        let _ = write!(s, "| {p} | {} |", paper_row(p.one_based()).map_or("-".into(), |r| format!("{:.2}", r.f1)));
        for m in Method::ALL {
            let f1 = results.iter().find(|r| r.pair == p && r.method == m.to_string()).map(|r| r.scores.f1);
            let _ = write!(s, " {} |", f1.map_or("-".into(), |v| format!("{:.2}", 100.0 * v)));
        }
        s.push('\n');
    }
    s
}

/// The demo's index.html: a summary first (what ran, the headline numbers,
/// what they say), then each step's tables and figures with captions.
struct IndexInputs<'a> {
    args: &'a DemoArgs,
    ds: &'a mvassoc_datasets::Dataset,
    frames: usize,
    results: &'a [PairResult],
    rows: &'a [GridRow],
    best: &'a [GridRow],
    assoc: &'a mvassoc_pipeline::associate::AssociationMetrics,
    figures: &'a [PathBuf],
    /// The frame drawn as associate/mosaic_FRAME.png.
    mosaic_frame: u32,
    min_confidence: Option<f32>,
    viewer: &'a mvassoc_report::ViewerSummary,
}

fn index_page(i: &IndexInputs, report: &Path) -> Result<mvassoc_report::index::IndexPage> {
    use mvassoc_report::index::{AllCameraHeadline, IndexPage, PairHeadline, Section};
    let read = |name: &str| std::fs::read_to_string(report.join(name)).unwrap_or_default();
    let rel = |p: &Path| p.strip_prefix(report).unwrap_or(p).display().to_string();
    let synthetic = i.ds.root.join(mvassoc_datasets::SYNTH_METADATA_FILE).is_file();
    let mut what_ran = vec![format!(
        "Dataset {} ({}, {} cameras, {}{}); matcher {} at {} working resolution; methods {} on the paper's eight camera pairs, each pair's 48 configurations of the paper's sweep, then all {} overlapping pairs at once with identities over time.",
        i.ds.root.display(),
        if synthetic { "the synthetic WILDTRACK-format scene" } else { "WILDTRACK layout" },
        i.ds.num_cameras(),
        frames_text(i.frames),
        if synthetic {
            let bodies = match i.args.bodies {
                mvassoc_synth::dataset::Bodies::Mannequin => "mannequins",
                mvassoc_synth::dataset::Bodies::Human => "MakeHuman bodies",
            };
            format!(", {} people ({bodies})", i.args.people)
        } else {
            String::new()
        },
        i.args.matcher_label(),
        i.args.size,
        Method::ALL.iter().map(|m| m.to_string()).collect::<Vec<_>>().join(", "),
        i.assoc.pairs.len(),
    )];
    what_ran.push("Calibration: the dataset's own, then perturbed at 0.25° / 5 cm (WILDTRACK's own error) and 1° / 20 cm. Boxes: the annotations, then the simulated detector's and CenterNet's from the pixels where they can be had.".into());
    let mut pairs = Vec::new();
    for b in i.best {
        let of = |m: &str| i.results.iter().find(|r| r.pair == b.pair && r.method == m).map(|r| r.scores.f1);
        let best_method = i.results.iter().filter(|r| r.pair == b.pair).max_by(|x, y| x.scores.f1.total_cmp(&y.scores.f1));
        let [x, y] = b.pair.one_based();
        pairs.push(PairHeadline {
            pair: format!("{x},{y}"),
            paper: paper_row([x, y]).map(|r| r.f1 / 100.0),
            best_of_48: b.scores.f1,
            best_of_48_config: format!("{}, theta {}, sigma {}", b.metric, b.theta, b.sigma),
            best_method: best_method.map_or(0.0, |r| r.scores.f1),
            best_method_name: best_method.map_or(String::new(), |r| r.method.clone()),
            geometric: of("geometric").unwrap_or(0.0),
        });
    }
    let a = i.assoc;
    let all_cameras = Some(AllCameraHeadline {
        method: a.method.to_string(),
        pairs: a.pairs.len(),
        pooled_f1: a.multiview.pooled.f1,
        ipaa_100: a.multiview.ipaa.ipaa_100,
        idf1: a.idf1,
        id_switches: a.id_switches,
        pairwise_f1: a.pairwise.pooled.f1,
        pairwise_ipaa_100: a.pairwise.ipaa.ipaa_100,
    });
    let mut notes = Vec::new();
    let (flat, maps) = theta_flat(i.rows);
    if !flat.is_empty() {
        notes.push(format!(
            "the heatmaps' rows are identical (F1 does not change with theta) for {}: {}",
            if flat.len() == maps { format!("every pair, with M4 and M5 ({maps} heatmaps)") } else { flat.join(", ") },
            match i.min_confidence {
                Some(c) if c as f64 >= *mvassoc_pipeline::sweep::THETAS.last().expect("thetas") => format!(
                    "every correspondence of the matcher has a confidence of at least {c:.2}, above the largest theta ({}), so the threshold removes none",
                    mvassoc_pipeline::sweep::THETAS.last().expect("thetas")
                ),
                Some(c) => format!("the correspondences the thresholds remove (the lowest confidence is {c:.2}) never change an assignment"),
                None => "the thresholds remove no correspondence that changes an assignment".into(),
            }
        ));
    }
    let heat_note = notes.first().map(|n| format!("<p class=\"note\">Note: {}</p>\n", mvassoc_report::html::esc(n))).unwrap_or_default();
    let best_all = i.best.iter().filter(|b| (b.scores.f1 - 1.0).abs() < 1e-12).count();
    if best_all == i.best.len() && !i.best.is_empty() {
        notes.push("every pair reaches 100 % F1 in some configuration: with so few frames or people Table 2 cannot tell the configurations apart (several cells are outlined as best).".into());
    }
    let heat_figs: Vec<(String, String)> = i
        .best
        .iter()
        .flat_map(|r| {
            let [a, b] = r.pair.one_based();
            ["M4", "M5"].map(|m| (format!("heatmaps/f1_{a}-{b}_{m}.png"), format!("F1 % of pair ({a},{b}) with {m} over theta (rows) and sigma in pixels (columns); the best outlined in red")))
        })
        .collect();
    let mut sections = vec![
        Section {
            id: "table2".into(),
            title: "Table 2, reproduced".into(),
            intro: "One row per camera pair (cameras 1-based): the best of the paper's 48 configurations (metric M4 or M5, theta a match-confidence threshold, sigma in pixels) by micro F1, beside the paper's figures for LoFTR on real WILDTRACK. Precision, recall and F1 in %.".into(),
            markdown: read("table2.md"),
            figures: Vec::new(),
            html: String::new(),
        },
        Section {
            id: "methods".into(),
            title: "Every method at the default configuration".into(),
            intro: "One row per camera pair, one column per method, F1 in %; the paper's best beside (docs/METHOD.md names each method).".into(),
            markdown: read("methods.md"),
            figures: Vec::new(),
            html: String::new(),
        },
        Section {
            id: "robustness".into(),
            title: "Robustness to calibration error".into(),
            intro: "One row per method and calibration error level (rotation in degrees, camera centre in cm): F1 in %, the worst (pair, seed) and the mean over pairs and seeds; then the same pairs with detector boxes, one row per pair, scored end to end against the annotations.".into(),
            markdown: read("robustness.md") + "\n" + &read("detections.md") + "\n" + &read("detections_full_body.md"),
            figures: vec![("robustness.png".into(), "F1 % against calibration error per method: thick lines the mean over pairs and seeds, dashed the worst pair".into())],
            html: String::new(),
        },
        Section {
            id: "all-cameras".into(),
            title: "All cameras at once, identities over time".into(),
            intro: "Rows: the all-camera association and each pair solved alone; pooled precision, recall and F1 over every pair, IPAA (the share of (frame, pair) samples whose association is 100 / 90 / 80 % right) in %; IDF1 and ID switches over time; then one row per pair.".into(),
            markdown: read("associate/metrics.md"),
            figures: vec![
                ("associate/map.png".into(), "The ground from above (world units): cameras, their fields of view, every identity's track".into()),
                (format!("associate/mosaic_{}.png", i.mosaic_frame), "The views of the first frame, boxes coloured and labelled by global id".into()),
            ],
            html: "<p>Files: <a href=\"associate/identities.json\">identities.json</a>, <a href=\"associate/metrics.json\">metrics.json</a>, <a href=\"associate/ground.csv\">ground.csv</a>, associate/mot/C1.txt ...</p>\n".into(),
        },
        Section {
            id: "boxes".into(),
            title: "Whose boxes: annotations against detectors".into(),
            intro: "One row per box source: the detector's recall, precision and F1 against the annotations (IoU ≥ 0.5), then the all-camera association's pooled F1, end-to-end F1, IDF1 (bounded by the detector's F1) in % and ID switches.".into(),
            markdown: read("boxes.md"),
            figures: Vec::new(),
            html: String::new(),
        },
        Section {
            id: "live".into(),
            title: "Live mode".into(),
            intro: "The frames replayed through a local NATS JetStream server to `mvassoc serve`, compared frame by frame with the batch online association.".into(),
            markdown: read("live.md") + "\n" + &read("video.md"),
            figures: Vec::new(),
            html: String::new(),
        },
        Section {
            id: "heatmaps".into(),
            title: "F1 over theta and sigma".into(),
            intro: "One heatmap per pair and metric: rows theta (the match-confidence threshold), columns sigma (pixels), cells F1 in %, the best configuration outlined in red.".into(),
            markdown: String::new(),
            figures: heat_figs,
            html: heat_note,
        },
        Section {
            id: "figures".into(),
            title: "Associations drawn".into(),
            intro: "For each pair, the first frame's association by fused (green: correct, red: wrong), and view a warped onto view b by the ground homography.".into(),
            markdown: String::new(),
            figures: i.figures.iter().map(|f| (rel(f), rel(f))).collect(),
            html: String::new(),
        },
    ];
    sections.insert(
        0,
        Section {
            id: "viewer".into(),
            title: "Interactive viewer".into(),
            intro: format!(
                "viewer.html: every frame ({}) and view with boxes coloured by global id, the map, click an identity to follow it, the ground truth as green/red links per camera pair. Static, works offline.",
                i.viewer.frames
            ),
            markdown: String::new(),
            figures: Vec::new(),
            html: "<p><a href=\"viewer.html\">Open the viewer</a></p>\n".into(),
        },
    );
    sections.push(Section {
        id: "files".into(),
        title: "Files".into(),
        intro: "Machine-readable results beside the tables.".into(),
        markdown: String::new(),
        figures: Vec::new(),
        html: "<p><a href=\"results.json\">results.json</a>, <a href=\"table2.csv\">table2.csv</a>, <a href=\"grid.csv\">grid.csv</a>, <a href=\"methods.md\">methods.md</a>, <a href=\"robustness.csv\">robustness.csv</a>, <a href=\"boxes.json\">boxes.json</a>.</p>\n".into(),
    });
    Ok(IndexPage {
        title: format!("mvassoc report: {} ({}, {})", i.ds.root.display(), frames_text(i.frames), i.args.matcher_label()),
        what_ran,
        pairs,
        all_cameras,
        notes,
        sections,
    })
}

fn frames_text(n: usize) -> String {
    format!("{n} frame{}", if n == 1 { "" } else { "s" })
}

/// The (pair, metric) whose F1 is the same at every theta for every sigma,
/// and how many (pair, metric) there are.
fn theta_flat(rows: &[GridRow]) -> (Vec<String>, usize) {
    let mut out = Vec::new();
    let mut keys: Vec<(mvassoc_assoc::eval::CameraPair, Method)> = Vec::new();
    for r in rows {
        if !keys.contains(&(r.pair, r.metric)) {
            keys.push((r.pair, r.metric));
        }
    }
    for &(pair, metric) in &keys {
        let cells: Vec<&GridRow> = rows.iter().filter(|r| r.pair == pair && r.metric == metric).collect();
        let flat = cells.iter().all(|c| cells.iter().filter(|d| d.sigma == c.sigma).all(|d| d.scores.f1 == c.scores.f1));
        if flat {
            let [a, b] = pair.one_based();
            out.push(format!("({a},{b}) {metric}"));
        }
    }
    (out, keys.len())
}
