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
    /// Working resolution.
    #[arg(long, default_value = "1280x720", value_name = "WxH")]
    pub size: mvassoc_geometry::ImageSize,
    #[command(flatten)]
    pub matcher: MatcherArgs,
    /// Correspondence cache folder (default: $MVASSOC_CACHE_DIR, else the XDG cache).
    #[arg(long, value_name = "DIR")]
    pub cache_dir: Option<PathBuf>,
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
    let (_, best) = sweep_and_write(&prepared.pairs, &cfg, &report, &title)?;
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
    let assoc = crate::cmd_associate::associate_and_write(&ds, &prepared_all, &cams, &opts, &report.join("associate"), &[first_frame])?;
    let assoc_md = mvassoc_pipeline::associate::metrics_markdown(&assoc.metrics);
    let assoc_html = format!(
        "{}<img src=\"associate/map.png\" alt=\"bird's-eye map of the identities\">\n<img src=\"associate/mosaic_{}.png\" alt=\"the views of frame {} with global ids\">\n<p>Files: <a href=\"associate/identities.json\">identities.json</a>, <a href=\"associate/metrics.json\">metrics.json</a>, <a href=\"associate/ground.csv\">ground.csv</a>, associate/mot/C1.txt ...</p>\n",
        md_table_to_html(&assoc_md),
        first_frame.0,
        first_frame.0
    );
    eprintln!("the same association with detector boxes (simulated, and CenterNet from the pixels) ...");
    let boxes_md = boxes_step(&ds, &run, &opts, matcher.as_ref(), &assoc.metrics, &report)?;
    write_output(&report.join("boxes.md"), &boxes_md)?;
    let assoc_html = format!("{assoc_html}{}", md_table_to_html(&boxes_md));
    eprintln!("live mode (replay -> serve through a local nats-server, when there is one) ...");
    let live_md = crate::cmd_live::demo_live_step(&ds, &run)?;
    write_output(&report.join("live.md"), &live_md)?;
    let assoc_html = format!("{assoc_html}{}", md_table_to_html(&live_md));
    eprintln!("video in (the frames as recordings -> seven cameras -> serve, when FFmpeg and nats-server are there) ...");
    let video_md = crate::cmd_video::demo_video_step(&ds, &run, &args.dir)?;
    write_output(&report.join("video.md"), &video_md)?;
    let assoc_html = format!("{assoc_html}{}", md_table_to_html(&video_md));
    write_output(&report.join("index.html"), &index_html(&title, &best, &comparison, &robustness, &assoc_html, &figures, &report))?;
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

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// A Markdown table as an HTML table (the only Markdown the report has).
fn md_table_to_html(md: &str) -> String {
    let mut html = String::new();
    let mut in_table = false;
    for line in md.lines() {
        let l = line.trim();
        if l.starts_with('|') {
            if l.contains("---") {
                continue;
            }
            let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
            let tag = if in_table { "td" } else { "th" };
            if !in_table {
                html.push_str("<table>\n");
                in_table = true;
            }
            html.push_str("<tr>");
            for c in cells {
                let _ = write!(html, "<{tag}>{}</{tag}>", esc(c));
            }
            html.push_str("</tr>\n");
        } else {
            if in_table {
                html.push_str("</table>\n");
                in_table = false;
            }
            if let Some(h) = l.strip_prefix("## ") {
                let _ = writeln!(html, "<h2>{}</h2>", esc(h));
            } else if let Some(h) = l.strip_prefix("# ") {
                let _ = writeln!(html, "<h2>{}</h2>", esc(h));
            } else if !l.is_empty() {
                let _ = writeln!(html, "<p>{}</p>", esc(l));
            }
        }
    }
    if in_table {
        html.push_str("</table>\n");
    }
    html
}

fn rel(p: &Path, base: &Path) -> String {
    p.strip_prefix(base).unwrap_or(p).display().to_string()
}

fn index_html(title: &str, best: &[GridRow], comparison: &str, robustness: &str, associate: &str, figures: &[PathBuf], report: &Path) -> String {
    let table2 = std::fs::read_to_string(report.join("table2.md")).unwrap_or_default();
    let mut h = String::from(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>mvassoc report</title>\n<style>body{font-family:sans-serif;margin:2em;max-width:1400px}table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}th{background:#eee}img{max-width:100%;margin:4px 0}.grid{display:grid;grid-template-columns:1fr 1fr;gap:8px}</style></head><body>\n",
    );
    let _ = writeln!(h, "<h1>{}</h1>", esc(title.trim_start_matches("# ")));
    h.push_str(&md_table_to_html(&table2));
    h.push_str(&md_table_to_html(comparison));
    h.push_str(&md_table_to_html(robustness));
    h.push_str("<img src=\"robustness.png\" alt=\"F1 against calibration error\">\n");
    h.push_str(associate);
    h.push_str("<h2>F1 over theta x sigma (best outlined in red)</h2>\n<div class=\"grid\">\n");
    for r in best {
        for m in ["M4", "M5"] {
            let [a, b] = r.pair.one_based();
            let _ = writeln!(h, "<img src=\"heatmaps/f1_{a}-{b}_{m}.png\" alt=\"F1 heatmap pair {a},{b} {m}\">");
        }
    }
    h.push_str("</div>\n<h2>Associations (fused; green: correct, red: wrong) and the homography warp of view a onto view b</h2>\n");
    for f in figures {
        let _ = writeln!(h, "<img src=\"{}\" alt=\"{}\">", rel(f, report), rel(f, report));
    }
    h.push_str("<p>Files: <a href=\"results.json\">results.json</a>, <a href=\"table2.csv\">table2.csv</a>, <a href=\"grid.csv\">grid.csv</a>, <a href=\"methods.md\">methods.md</a>, <a href=\"robustness.csv\">robustness.csv</a>.</p>\n</body></html>\n");
    h
}
