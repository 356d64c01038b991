//! Degenerate scale (issue 15.4) through `mvassoc eval --method geometric` on
//! generated annotation folders (wildtrack-mini's calibrations): 5,000 boxes in a
//! view of one frame is refused with a one-line error naming the file; at the
//! limit (1,000) a frame is associated; boxes of zero size, far outside the
//! image or absurdly large are associated with finite scores; boxes of negative
//! size are refused naming the file; 10,000 frames run through. The time and
//! memory figures behind the limit are in BENCHMARKS.md ("Reliability").

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn mvassoc(args: &[&str]) -> (bool, String, String, Duration) {
    let t0 = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_mvassoc")).args(args).output().unwrap();
    let dt = t0.elapsed();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into(), dt)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A dataset folder: wildtrack-mini's calibrations and no annotations yet.
fn dataset(root: &Path) -> PathBuf {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-mini/calibrations");
    for sub in ["intrinsic_zero", "extrinsic"] {
        let dir = root.join("calibrations").join(sub);
        std::fs::create_dir_all(&dir).unwrap();
        for e in std::fs::read_dir(fixture.join(sub)).unwrap().flatten() {
            std::fs::copy(e.path(), dir.join(e.file_name())).unwrap();
        }
    }
    std::fs::create_dir_all(root.join("annotations_positions")).unwrap();
    root.to_path_buf()
}

/// One person: its box per view (`None`: not visible), as the annotation JSON writes it.
fn person(out: &mut String, id: usize, boxes: &[Option<[f64; 4]>; 7]) {
    if !out.ends_with('[') {
        out.push(',');
    }
    write!(out, r#"{{"personID":{id},"positionID":0,"views":["#).unwrap();
    for (v, b) in boxes.iter().enumerate() {
        let [x0, y0, x1, y1] = b.unwrap_or([-1.0; 4]);
        let sep = if v == 0 { "" } else { "," };
        write!(out, r#"{sep}{{"viewNum":{v},"xmin":{x0:?},"ymin":{y0:?},"xmax":{x1:?},"ymax":{y1:?}}}"#).unwrap();
    }
    out.push_str("]}");
}

/// A frame of `n` persons, each seen by views 1 and 4 (C1, C4) at spread-out places.
fn crowd(n: usize) -> String {
    let mut out = String::from("[");
    for i in 0..n {
        let (x, y) = (((i * 37) % 1860) as f64, ((i * 53) % 900) as f64);
        let b = Some([x, y, x + 40.0, y + 120.0]);
        person(&mut out, i, &[b, None, None, b, None, None, None]);
    }
    out.push(']');
    out
}

fn write_frame(root: &Path, frame: u32, json: &str) -> PathBuf {
    let p = root.join(format!("annotations_positions/{frame:08}.json"));
    std::fs::write(&p, json).unwrap();
    p
}

fn error_line(err: &str) -> &str {
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line: {err}");
    lines[0]
}

#[test]
fn five_thousand_boxes_in_a_view_are_refused_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    for f in [0, 10] {
        write_frame(&ds, f, &crowd(20));
    }
    let crowded = write_frame(&ds, 5, &crowd(5_000));
    let out = tmp.path().join("out");
    let (ok, _, err, dt) = mvassoc(&["eval", "--dataset", s(&ds), "--method", "geometric", "--pairs", "1-4", "--out", s(&out)]);
    assert!(!ok);
    let line = error_line(&err);
    assert!(line.contains(s(&crowded)) && line.contains("5000 boxes in view C1, more than the 1000 per view and frame"), "{line}");
    assert!(dt < Duration::from_secs(30), "refusing took {dt:?}");
    assert!(!out.join("results.json").exists());
    // Pairs that do not look at the crowded views are evaluated.
    let (ok, _, err, _) = mvassoc(&["eval", "--dataset", s(&ds), "--method", "geometric", "--pairs", "2-3", "--out", s(&out)]);
    assert!(ok, "{err}");
}

#[test]
fn a_frame_at_the_limit_is_associated_one_more_box_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    write_frame(&ds, 0, &crowd(1_000));
    let out = tmp.path().join("out");
    let args = ["eval", "--dataset", s(&ds), "--method", "geometric", "--no-refine", "--pairs", "1-4", "--out", s(&out)];
    let (ok, _, err, dt) = mvassoc(&args);
    assert!(ok, "{err}");
    assert!(dt < Duration::from_secs(60), "{dt:?}");
    let results: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(results[0]["frames"], 1);
    let p = write_frame(&ds, 0, &crowd(1_001));
    let (ok, _, err, _) = mvassoc(&args);
    assert!(!ok);
    let line = error_line(&err);
    assert!(line.contains(s(&p)) && line.contains("1001 boxes in view C1"), "{line}");
}

#[test]
fn degenerate_boxes_are_associated_with_finite_scores() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    // Per person and view one kind of box, rotating: zero size, zero width, zero height,
    // 1e300 away, a billion pixels off, a trillion pixels large, and an ordinary box.
    let kinds = |k: usize, x: f64, y: f64| -> [f64; 4] {
        match k % 7 {
            0 => [x, y, x, y],
            1 => [x, y, x, y + 100.0],
            2 => [x, y, x + 40.0, y],
            3 => [1e300, -1e300, 1e300, -1e300],
            4 => [-1e9, -1e9, -1e9 + 40.0, -1e9 + 120.0],
            5 => [x, y, x + 1e12, y + 1e12],
            _ => [x, y, x + 40.0, y + 120.0],
        }
    };
    for f in 0..12u32 {
        let mut out = String::from("[");
        for i in 0..25usize {
            let boxes: [Option<[f64; 4]>; 7] = std::array::from_fn(|v| {
                let (x, y) = (((i * 71 + v * 13) % 1800) as f64, ((i * 29 + f as usize * 7) % 900) as f64);
                Some(kinds(i + v + f as usize, x, y))
            });
            person(&mut out, i, &boxes);
        }
        out.push(']');
        write_frame(&ds, 5 * f, &out);
    }
    let out = tmp.path().join("out");
    for extra in [&[][..], &["--no-refine"], &["--ground-model", "fixed"]] {
        let mut args = vec!["eval", "--dataset", s(&ds), "--method", "geometric", "--pairs", "paper", "--out", s(&out)];
        args.extend_from_slice(extra);
        let (ok, _, err, _) = mvassoc(&args);
        assert!(ok, "{extra:?}: {err}");
        let results: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
        assert_eq!(results.as_array().unwrap().len(), 8);
        for r in results.as_array().unwrap() {
            for k in ["precision", "recall", "f1"] {
                let v = r[k].as_f64().unwrap_or_else(|| panic!("{extra:?}: {k} is not a number: {r}"));
                assert!((0.0..=1.0).contains(&v), "{extra:?}: {k} = {v}");
            }
        }
    }

    // A box of negative size is refused, naming the file.
    let mut bad = String::from("[");
    person(&mut bad, 7, &[Some([100.0, 100.0, 60.0, 200.0]), None, None, None, None, None, None]);
    bad.push(']');
    let p = write_frame(&ds, 5, &bad);
    let (ok, _, err, _) = mvassoc(&["eval", "--dataset", s(&ds), "--method", "geometric", "--pairs", "paper", "--out", s(&out)]);
    assert!(!ok);
    let line = error_line(&err);
    assert!(line.contains(s(&p)) && line.contains("xmax < xmin"), "{line}");
}

#[test]
fn ten_thousand_frames_run_through() {
    // Cylinder people seen by WILDTRACK's cameras: boxes the ground geometry agrees
    // with, so refinement has every frame's associations to work on.
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-mini");
    let rig = mvassoc_datasets::Dataset::open(&fixture, None).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    for f in 0..10_000u32 {
        let people = mvassoc_datasets::scene::random_cylinders(&rig.description, PEOPLE, rig.description.cm(70.0), u64::from(f));
        let mut json = String::from("[");
        for c in &people {
            let boxes: [Option<[f64; 4]>; 7] =
                std::array::from_fn(|v| c.standing_box(&rig.cameras[v]).map(|b| [b.xmin, b.ymin, b.xmax, b.ymax].map(f64::round)));
            person(&mut json, c.person_id as usize, &boxes);
        }
        json.push(']');
        write_frame(&ds, f, &json);
    }
    let out = tmp.path().join("out");
    let (ok, _, err, dt) = mvassoc(&["eval", "--dataset", s(&ds), "--method", "geometric", "--pairs", "1-4", "--out", s(&out)]);
    assert!(ok, "{err}");
    assert!(dt < Duration::from_secs(120), "{dt:?}");
    let results: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(results[0]["frames"], 10_000);
    assert!(results[0]["f1"].as_f64().unwrap() > 0.9, "{}", results[0]);
}

const PEOPLE: usize = 8;
