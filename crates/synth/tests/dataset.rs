//! Acceptance tests of issue 3 at reduced size (the crate is unoptimised in
//! the test profile): the reader reads the output, boxes hold the rendered
//! people, boxes stand on the feet, geometric association works, output is
//! deterministic, bad arguments and interrupted runs are handled.

use mvassoc_datasets::{CameraIndex, Dataset, DatasetDescription, DatasetKind};
use mvassoc_geometry::ImageSize;
use mvassoc_synth::render::actors_at;
use mvassoc_synth::{render_dataset, render_frame, SynthConfig};
use std::path::Path;

fn config(out: &Path, frames: usize, people: usize, size: ImageSize, cameras: &[usize]) -> SynthConfig {
    SynthConfig { people, seed: 7, size, cameras: cameras.to_vec(), ..SynthConfig::new(out, frames) }
}

#[test]
fn the_reader_reads_the_output_and_boxes_hold_the_people_and_stand_on_their_feet() {
    let t = tempfile::tempdir().unwrap();
    let size = ImageSize::new(480, 270);
    let cfg = config(t.path(), 3, 25, size, &[0, 1, 2, 3, 4, 5, 6]);
    let mut calls = Vec::new();
    render_dataset(&cfg, |d, n| calls.push((d, n))).unwrap();
    assert_eq!(calls.last(), Some(&(3, 3)), "progress reaches the end");

    let ds = Dataset::open(t.path(), None).unwrap();
    assert_eq!(ds.description.kind, DatasetKind::Wildtrack);
    assert_eq!(ds.frames.iter().map(|f| f.0).collect::<Vec<_>>(), vec![0, 5, 10]);
    assert_eq!(ds.num_cameras(), 7);
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let cams = cfg.cameras_at_size();
    for (read, written) in ds.cameras.iter().zip(&cams) {
        assert_eq!(read.size, size);
        assert!((read.k - written.k).norm() < 1e-3 && (read.r - written.r).norm() < 1e-6 && (read.t - written.t).norm() < 1e-3);
    }

    let scene = cfg.scene().expect("a mannequin scene");
    let mut boxes_checked = 0;
    let mut worst_containment: f64 = 1.0;
    let mut worst_foot: f64 = 0.0;
    for (k, &f) in ds.frames.iter().enumerate() {
        let ann = ds.annotations(f).unwrap();
        assert_eq!(ann.persons.len(), 25);
        let fr = render_frame(&cfg, &scene, &cams, k, true);
        let actors = actors_at(&scene, k);
        for (c, view) in &fr.views {
            let img = ds.load_image(CameraIndex(*c), f).unwrap();
            assert_eq!(img.as_raw(), view.rgb.as_raw(), "written image is the rendered one");
            let ids = view.person_ids.as_ref().unwrap();
            let depth = view.depth.as_ref().unwrap();
            assert!(depth.iter().all(|d| *d > 0.0));
            for p in &ann.persons {
                let i = p.person_id as usize;
                // positionID is the foot's grid cell.
                let g = desc.position_to_world(p.position_id).unwrap();
                assert!((g.x - actors[i].cx).abs() <= 1.25 + 1e-9 && (g.y - actors[i].cy).abs() <= 1.25 + 1e-9);
                let Some(b) = p.boxes[*c] else { continue };
                boxes_checked += 1;
                let (mut inside, mut total) = (0usize, 0usize);
                for (idx, &id) in ids.iter().enumerate() {
                    if id == i as i32 {
                        total += 1;
                        let (x, y) = ((idx % size.width as usize) as f64, (idx / size.width as usize) as f64);
                        inside += b.contains(x, y) as usize;
                    }
                }
                assert!(total > 0, "a box is only given to a visible person (C{}, person {i})", c + 1);
                let frac = inside as f64 / total as f64;
                worst_containment = worst_containment.min(frac);
                assert!(frac >= 0.95, "C{}, frame {}, person {i}: box holds {:.1}% of its pixels", c + 1, f.0, 100.0 * frac);
                let foot = cams[*c].project(&actors[i].foot()).unwrap();
                let bc = b.bottom_centre();
                let err = (foot - bc).norm();
                worst_foot = worst_foot.max(err);
                assert!(err <= 2.0, "C{}, person {i}: foot {foot} is {err:.2} px from the box bottom-centre {bc}", c + 1);
            }
            // Everybody who shows a fair number of pixels has a box.
            for (i, &vis) in view.visible_pixels.iter().enumerate() {
                if vis as f64 > 0.5 * view.unoccluded_pixels[i] as f64 && vis > 200 {
                    assert!(ann.persons[i].boxes[*c].is_some(), "C{}, person {i} is plainly visible but has no box", c + 1);
                }
            }
        }
    }
    eprintln!("{boxes_checked} boxes; worst containment {worst_containment:.3}; worst foot error {worst_foot:.2} px");
    assert!(boxes_checked > 100, "only {boxes_checked} boxes");
}

#[test]
fn geometric_association_finds_the_people_on_pairs_1_4_and_1_6() {
    let t = tempfile::tempdir().unwrap();
    let cfg = config(t.path(), 10, 25, ImageSize::new(960, 540), &[0, 3, 5]);
    render_dataset(&cfg, |_, _| {}).unwrap();
    let ds = Dataset::open(t.path(), None).unwrap();
    assert_eq!(ds.frames.len(), 10);
    let anns: Vec<_> = ds.frames.iter().map(|&f| ds.annotations(f).unwrap()).collect();
    for (a, b) in [(0, 3), (0, 5)] {
        let (mut tp, mut fp, mut fn_) = (0u64, 0u64, 0u64);
        for ann in &anns {
            let (ba, bb) = (ann.boxes_in(CameraIndex(a)), ann.boxes_in(CameraIndex(b)));
            let pairs = geometric_pairs(&ds.cameras[a], &ba, &ds.cameras[b], &bb);
            let ids_a: Vec<i64> = ba.iter().map(|(k, _)| ann.persons[*k].person_id).collect();
            let ids_b: Vec<i64> = bb.iter().map(|(k, _)| ann.persons[*k].person_id).collect();
            let positives = ids_a.iter().filter(|id| ids_b.contains(id)).count() as u64;
            let t = pairs.iter().filter(|&&(i, j)| ids_a[i] == ids_b[j]).count() as u64;
            tp += t;
            fp += pairs.len() as u64 - t;
            fn_ += positives - t;
        }
        let f1 = 2.0 * tp as f64 / (2 * tp + fp + fn_) as f64;
        eprintln!("pair ({},{}): tp {tp} fp {fp} fn {fn_} F1 {f1:.4}", a + 1, b + 1);
        assert!(tp >= 50, "too few people seen by both views");
        assert!(f1 >= 0.97, "pair ({},{}): F1 {f1:.4}", a + 1, b + 1);
    }
}

/// The geometric association of docs/METHOD.md §4, written out here so that this
/// crate's tests do not depend on the association crate: each box's
/// bottom-centre back-projected to the ground Z = 0, G = exp(-d^2 / (2 s^2))
/// with s = 50 cm, pairs taken greedily by decreasing G (each box once),
/// kept when G >= tau = 0.05.
fn geometric_pairs(
    ca: &mvassoc_geometry::Camera,
    ba: &[(usize, mvassoc_geometry::PixelBox)],
    cb: &mvassoc_geometry::Camera,
    bb: &[(usize, mvassoc_geometry::PixelBox)],
) -> Vec<(usize, usize)> {
    let foot = |c: &mvassoc_geometry::Camera, b: &mvassoc_geometry::PixelBox| c.back_project_to_plane(&b.bottom_centre(), 0.0);
    let mut cand = Vec::new();
    for (i, (_, x)) in ba.iter().enumerate() {
        for (j, (_, y)) in bb.iter().enumerate() {
            if let (Some(p), Some(q)) = (foot(ca, x), foot(cb, y)) {
                let d2 = (p.x - q.x).powi(2) + (p.y - q.y).powi(2);
                cand.push(((-d2 / (2.0 * 50.0 * 50.0)).exp(), i, j));
            }
        }
    }
    cand.sort_by(|x, y| y.0.total_cmp(&x.0));
    let (mut used_a, mut used_b) = (vec![false; ba.len()], vec![false; bb.len()]);
    let mut out = Vec::new();
    for (g, i, j) in cand {
        if g >= 0.05 && !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            out.push((i, j));
        }
    }
    out
}

fn files(root: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.strip_prefix(root).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn the_same_seed_gives_byte_identical_output_and_another_seed_differs() {
    let size = ImageSize::new(240, 135);
    let (a, b, c) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    render_dataset(&config(a.path(), 2, 10, size, &[0, 4]), |_, _| {}).unwrap();
    render_dataset(&config(b.path(), 2, 10, size, &[0, 4]), |_, _| {}).unwrap();
    let mut other = config(c.path(), 2, 10, size, &[0, 4]);
    other.seed = 8;
    render_dataset(&other, |_, _| {}).unwrap();
    let (fa, fb, fc) = (files(a.path()), files(b.path()), files(c.path()));
    assert_eq!(fa.len(), 2 * 14 + 1 + 1 + 2 + 4, "7+7 calibrations (as given and exact), metadata, visibility, 2 annotations, 2x2 images");
    assert!(fa.iter().all(|(n, _)| !n.contains(".tmp")), "no temporary file is left");
    assert_eq!(fa, fb, "same arguments, same bytes");
    for ((na, da), (nc, dc)) in fa.iter().zip(&fc) {
        assert_eq!(na, nc);
        if na.ends_with(".png") || na.starts_with("annotations") {
            assert_ne!(da, dc, "{na} does not depend on the seed");
        }
    }
}

/// The synth binary, drawing mannequins unless `human` (the default bodies,
/// whose assets would be fetched).
fn synth_bin(human: bool) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_mvassoc-synth"));
    if !human {
        c.args(["--bodies", "mannequin"]);
    }
    c
}

#[test]
fn bad_arguments_give_a_one_line_error() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("ds");
    let file = t.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    let out_s = out.to_str().unwrap();
    let under_file = file.join("sub");
    // A model cache whose human assets lack the rig.
    let models = t.path().join("models");
    let assets = models.join(mvassoc_synth::human::assets::ASSETS_FOLDER);
    std::fs::create_dir_all(assets.join("mpfb2/3dobjs")).unwrap();
    std::fs::write(mvassoc_synth::human::assets::base_mesh(&assets), "v 0 0 0\nv 1 0 0\nv 0 1 0\ng body\nf 1 2 3\n").unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        // The default bodies are MakeHuman's.
        (vec!["--out", out_s, "--models", models.to_str().unwrap()], "rig.default.json"),
        (vec!["--out", out_s, "--frames", "0"], "--frames must be at least 1"),
        (vec!["--out", out_s, "--cameras", "1,9"], "camera 9 does not exist"),
        (vec!["--out", out_s, "--cameras", "0"], "camera 0 does not exist"),
        (vec!["--out", out_s, "--cameras", "x"], "'x' is not a camera number"),
        (vec!["--out", out_s, "--size", "640"], "WxH"),
        (vec!["--out", out_s, "--calib-error", "-1,5"], "must be a finite number >= 0"),
        (vec!["--out", out_s, "--calib-error", "0.25"], "not two numbers DEG,CM"),
        (vec!["--out", under_file.to_str().unwrap(), "--frames", "1"], "cannot create folder"),
        (vec!["--out", file.to_str().unwrap(), "--frames", "1"], "not a folder"),
        (vec!["--out", t.path().to_str().unwrap(), "--frames", "1"], "not empty and was not written by mvassoc synth"),
    ];
    for (args, want) in cases {
        let o = synth_bin(args.contains(&"--models")).args(&args).arg("--quiet").output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: {err}");
        if !want.contains("WxH") && args[2] != "--calib-error" {
            // (Argument syntax errors are clap's, with a usage hint after them.)
            assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: not one line: {err}");
        }
    }
    assert!(!out.exists(), "nothing is written on a bad argument");
}

#[test]
fn an_interrupted_run_leaves_no_half_written_image() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("ds");
    let mut child = synth_bin(false)
        .args(["--out", out.to_str().unwrap(), "--frames", "500", "--people", "10", "--size", "320x180", "--quiet"])
        .spawn()
        .unwrap();
    // Wait until some frames exist, then kill it mid-run.
    let ann = out.join("annotations_positions");
    let start = std::time::Instant::now();
    while std::fs::read_dir(&ann).map(|d| d.count()).unwrap_or(0) < 2 && start.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(137));
    child.kill().unwrap();
    child.wait().unwrap();
    // Every file that looks like an image is a whole image.
    for c in 1..=7 {
        for e in std::fs::read_dir(out.join(format!("Image_subsets/C{c}"))).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "png") {
                let img = image::open(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                assert_eq!((img.width(), img.height()), (320, 180));
            }
        }
    }
    // The reader sees only complete frames, and they all load.
    let ds = Dataset::open(&out, None).unwrap();
    assert!(ds.frames.len() >= 2 && ds.frames.len() < 500);
    for &f in &ds.frames {
        ds.annotations(f).unwrap();
        for c in 0..7 {
            ds.load_image(CameraIndex(c), f).unwrap();
        }
    }
}

#[test]
fn output_does_not_depend_on_the_number_of_threads() {
    let cfg = config(Path::new("unused"), 2, 12, ImageSize::new(200, 112), &[0, 5]);
    let scene = cfg.scene().expect("a mannequin scene");
    let cams = cfg.cameras_at_size();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let a = one.install(|| render_frame(&cfg, &scene, &cams, 1, true));
    let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
    let b = three.install(|| render_frame(&cfg, &scene, &cams, 1, true));
    assert_eq!(a.persons, b.persons);
    for ((ca, va), (cb, vb)) in a.views.iter().zip(&b.views) {
        assert_eq!(ca, cb);
        assert_eq!(va.rgb.as_raw(), vb.rgb.as_raw());
        assert_eq!(va.person_ids, vb.person_ids);
        assert_eq!(va.visible_pixels, vb.visible_pixels);
    }
}

#[test]
fn a_rerun_into_an_earlier_output_replaces_it_whole() {
    let t = tempfile::tempdir().unwrap();
    let size = ImageSize::new(160, 90);
    render_dataset(&config(t.path(), 3, 5, size, &[0, 1]), |_, _| {}).unwrap();
    let mut second = config(t.path(), 2, 5, size, &[1]);
    second.seed = 9;
    render_dataset(&second, |_, _| {}).unwrap();
    let ds = Dataset::open(t.path(), None).unwrap();
    assert_eq!(ds.frames.len(), 2, "the first run's third frame is gone");
    assert_eq!(std::fs::read_dir(t.path().join("Image_subsets/C1")).unwrap().count(), 0, "C1 is not part of the second run");
    let fresh = tempfile::tempdir().unwrap();
    render_dataset(&SynthConfig { out: fresh.path().to_path_buf(), ..second.clone() }, |_, _| {}).unwrap();
    for f in ["annotations_positions/00000005.json", "Image_subsets/C2/00000005.png", "mvassoc-synth.json"] {
        assert_eq!(std::fs::read(t.path().join(f)).unwrap(), std::fs::read(fresh.path().join(f)).unwrap(), "{f}");
    }
}


#[test]
fn a_calibration_error_changes_only_the_written_calibrations() {
    use mvassoc_geometry::CalibrationError;
    let size = ImageSize::new(240, 135);
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let exact = config(a.path(), 2, 10, size, &[0, 4]);
    render_dataset(&exact, |_, _| {}).unwrap();
    let off = SynthConfig { calib_error: CalibrationError { rotation_deg: 1.0, centre_cm: 20.0 }, calib_seed: 3, ..config(b.path(), 2, 10, size, &[0, 4]) };
    render_dataset(&off, |_, _| {}).unwrap();
    let (fa, fb) = (files(a.path()), files(b.path()));
    assert_eq!(fa.len(), fb.len());
    for ((na, da), (nb, db)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        let changed = na.starts_with("calibrations/extrinsic") || na.starts_with("mvassoc-synth.json");
        if changed {
            assert_ne!(da, db, "{na} carries the error");
        } else {
            assert_eq!(da, db, "{na} must not depend on the calibration error");
        }
    }
    // The dataset reads the perturbed cameras; calibrations_exact holds the truth.
    let ds = Dataset::open(b.path(), None).unwrap();
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let exact_cams = mvassoc_datasets::load_cameras(&b.path().join("calibrations_exact"), &desc).unwrap();
    for (read, truth) in ds.cameras.iter().zip(&exact_cams) {
        let angle = (((read.r * truth.r.transpose()).trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
        assert!((angle - 1.0).abs() < 1e-3, "rotation off by {angle} degrees");
        assert!(((read.centre() - truth.centre()).norm() - 20.0).abs() < 1e-2, "centre moved by 20 cm");
    }
    // Deterministic per calibration seed.
    let c = tempfile::tempdir().unwrap();
    render_dataset(&SynthConfig { out: c.path().to_path_buf(), ..off.clone() }, |_, _| {}).unwrap();
    assert_eq!(files(c.path()), fb);
}

#[test]
fn simulated_detections_are_deterministic_inside_the_image_and_leave_images_alone() {
    let size = ImageSize::new(480, 270);
    let (a, b, c) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let plain = config(a.path(), 2, 20, size, &[0, 3, 5]);
    render_dataset(&plain, |_, _| {}).unwrap();
    let with = SynthConfig { detections: true, ..config(b.path(), 2, 20, size, &[0, 3, 5]) };
    render_dataset(&with, |_, _| {}).unwrap();
    render_dataset(&SynthConfig { out: c.path().to_path_buf(), ..with.clone() }, |_, _| {}).unwrap();
    let (fa, fb) = (files(a.path()), files(b.path()));
    assert_eq!(fb, files(c.path()), "deterministic");
    for (n, bytes) in &fa {
        if n.ends_with(".png") || n.starts_with("annotations") || n.starts_with("calibrations") {
            assert_eq!(Some(bytes), fb.iter().find(|(m, _)| m == n).map(|(_, d)| d), "{n} changed with --detections");
        }
    }
    let ds = Dataset::open(b.path(), None).unwrap();
    let dets = mvassoc_datasets::Detections::read_dir(&b.path().join("detections"), 7, 0.0).unwrap();
    let mut n = 0;
    for c in [0, 3, 5] {
        for &f in &ds.frames {
            for d in dets.in_frame(CameraIndex(c), f) {
                n += 1;
                let bx = d.bbox;
                assert!(bx.xmin >= 0.0 && bx.ymin >= 0.0 && bx.xmax <= 480.0 && bx.ymax <= 270.0 && bx.xmax > bx.xmin, "{bx:?}");
                assert!(d.confidence > 0.0 && d.confidence <= 1.0);
            }
        }
        // Cameras that were not rendered detect nobody.
        assert!(ds.frames.iter().all(|&f| dets.in_frame(CameraIndex(1), f).is_empty()));
    }
    assert!(n > 20, "{n} detections");
}

/// Share of a run's detections whose box overlaps an annotated box of its
/// view by IoU >= 0.5 (the scoring's threshold, docs/METHOD.md §5.2).
fn share_on_annotations(root: &Path, dir: &str, cameras: &[usize]) -> (usize, usize) {
    let ds = Dataset::open(root, None).unwrap();
    let dets = mvassoc_datasets::Detections::read_dir(&root.join(dir), 7, 0.0).unwrap();
    let (mut on, mut all) = (0, 0);
    for &c in cameras {
        for &f in &ds.frames {
            let truth = ds.annotations(f).unwrap().boxes_in(CameraIndex(c));
            for d in dets.in_frame(CameraIndex(c), f) {
                all += 1;
                on += usize::from(truth.iter().any(|(_, t)| d.bbox.iou(t) >= 0.5));
            }
        }
    }
    (on, all)
}

#[test]
fn full_body_detections_box_the_whole_person_and_differ_only_in_the_boxes_of_people() {
    let size = ImageSize::new(480, 270);
    let cams = [0, 3, 5];
    let t = tempfile::tempdir().unwrap();
    render_dataset(&SynthConfig { detections: true, ..config(t.path(), 3, 25, size, &cams) }, |_, _| {}).unwrap();
    let read = |dir: &str, c: usize| std::fs::read_to_string(t.path().join(format!("{dir}/C{}.txt", c + 1))).unwrap();
    for c in cams {
        let (v, f) = (read("detections", c), read("detections_full_body", c));
        assert_ne!(v, f, "camera {}", c + 1);
        // The same draws: the same frames and confidences, line for line
        // (false alarms, at the end of each frame, identical).
        let key = |l: &str| {
            let t: Vec<&str> = l.split(',').collect();
            (t[0].to_string(), t[6].to_string())
        };
        assert_eq!(v.lines().map(key).collect::<Vec<_>>(), f.lines().map(key).collect::<Vec<_>>(), "camera {}", c + 1);
    }
    // A visible-part box of a partly hidden person is cut, and below IoU 0.5
    // with the full-body annotation; a full-body box is not.
    let (on_v, all_v) = share_on_annotations(t.path(), "detections", &cams);
    let (on_f, all_f) = share_on_annotations(t.path(), "detections_full_body", &cams);
    assert!(all_v > 30 && all_f > 30, "{all_v} and {all_f} detections");
    let (sv, sf) = (on_v as f64 / all_v as f64, on_f as f64 / all_f as f64);
    assert!(sf >= 0.9 && sf > sv + 0.05, "share on an annotation: visible {sv:.3} ({on_v}/{all_v}), full-body {sf:.3} ({on_f}/{all_f})");
    // `sources/` names the person each box was drawn round: a full-body box
    // overlaps that person's annotated box by IoU >= 0.5, a visible-part box
    // lies (but for its jitter) inside it; each person once per view; false
    // alarms -1.
    let ds = Dataset::open(t.path(), None).unwrap();
    for dir in ["detections", "detections_full_body"] {
        let dets = mvassoc_datasets::Detections::read_dir(&t.path().join(dir), 7, 0.0).unwrap();
        let src = dets.read_simulated_sources(&t.path().join(dir), 0.0).unwrap().expect("sources/ written");
        let (mut fits, mut people, mut alarms) = (0, 0, 0);
        for &c in &cams {
            for &f in &ds.frames {
                let ann = ds.annotations(f).unwrap();
                let mut seen = std::collections::HashSet::new();
                for d in src.in_frame(CameraIndex(c), f) {
                    if d.track_id < 0 {
                        alarms += 1;
                        continue;
                    }
                    assert!(seen.insert(d.track_id), "{dir}: person {} twice in C{} frame {}", d.track_id, c + 1, f.0);
                    people += 1;
                    let body = ann.persons.iter().find(|p| p.person_id == d.track_id).and_then(|p| p.boxes[c]);
                    let fit = body.is_some_and(|b| {
                        if dir == "detections" {
                            d.bbox.intersection_area(&b) >= 0.8 * d.bbox.area()
                        } else {
                            d.bbox.iou(&b) >= 0.5
                        }
                    });
                    fits += usize::from(fit);
                }
            }
        }
        assert!(people > 30 && fits as f64 >= 0.9 * people as f64, "{dir}: {fits} of {people} boxes fit their source person");
        assert!(alarms as f64 <= 0.2 * people as f64, "{dir}: {alarms} false alarms");
    }
}
