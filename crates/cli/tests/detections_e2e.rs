//! Detector boxes as input, end to end (issue 11 items 1-2): MOTChallenge
//! files written from the bundled fixture's annotations with one person
//! dropped per camera and frame, a false alarm, jittered edges and a low-
//! confidence duplicate; `eval --boxes` scores end to end and association
//! only, with the detector's recall and precision, and bad files give
//! one-line errors naming file and line.

use mvassoc_datasets::{CameraIndex, Dataset};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

fn mvassoc(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mvassoc")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-mini")
}

/// Writes C1.txt ... from the annotations: every box slightly jittered, the
/// first person of each view dropped, a false alarm and a duplicate at
/// confidence 0.1 per frame.
fn write_detections(dir: &Path) -> (u64, u64) {
    let ds = Dataset::open(&fixture(), None).unwrap();
    std::fs::create_dir_all(dir).unwrap();
    let (mut kept, mut dropped) = (0, 0);
    for c in 0..ds.num_cameras() {
        let mut text = String::new();
        for &f in &ds.frames {
            let ann = ds.annotations(f).unwrap();
            for (k, (_, b)) in ann.boxes_in(CameraIndex(c)).into_iter().enumerate() {
                if k == 0 {
                    dropped += 1;
                    continue;
                }
                kept += 1;
                let (w, h) = (b.xmax - b.xmin, b.ymax - b.ymin);
                let j = 0.02 * h * if k % 2 == 0 { 1.0 } else { -1.0 };
                writeln!(text, "{},-1,{:.2},{:.2},{:.2},{:.2},0.9,-1,-1,-1", f.0, b.xmin + j, b.ymin - j, w, h + j).unwrap();
                if k == 1 {
                    writeln!(text, "{},-1,{:.2},{:.2},{:.2},{:.2},0.1,-1,-1,-1", f.0, b.xmin + 3.0, b.ymin, w, h).unwrap();
                }
            }
            writeln!(text, "{},-1,5,5,40,90,0.8", f.0).unwrap();
        }
        std::fs::write(dir.join(format!("C{}.txt", c + 1)), text).unwrap();
    }
    (kept, dropped)
}

#[test]
fn eval_with_detections_scores_end_to_end_and_association() {
    let tmp = tempfile::tempdir().unwrap();
    let boxes = tmp.path().join("boxes");
    let (kept, dropped) = write_detections(&boxes);
    assert!(kept > 10 * dropped);
    let out = tmp.path().join("eval");
    let fx = fixture();
    let (ok, table, err) = mvassoc(&[
        "eval", "--dataset", fx.to_str().unwrap(), "--method", "geometric", "--pairs", "1-4,4-7", "--boxes", boxes.to_str().unwrap(),
        "--min-conf", "0.5", "--out", out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(table.contains("end-to-end F1 %") && table.contains("detector recall") && table.contains("the detections allow"), "{table}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    for r in v.as_array().unwrap() {
        let (e, a) = (&r["end_to_end"], &r["association"]);
        assert_eq!(e["tp"], a["tp"], "{r}");
        assert_eq!(e["fp"], a["fp"]);
        // Dropping a person per view loses end-to-end recall, not association recall.
        assert!(e["fn"].as_u64().unwrap() > a["fn"].as_u64().unwrap(), "{r}");
        assert!(a["f1"].as_f64().unwrap() > 0.95, "{r}");
        // What the detections allow: every person detected in both views paired,
        // nothing else: between the method's end-to-end F1 and 1, and exactly
        // the bound of those counts.
        let bound = r["end_to_end_bound"].as_f64().unwrap();
        let (a_pos, e_pos) = (a["tp"].as_u64().unwrap() + a["fn"].as_u64().unwrap(), e["tp"].as_u64().unwrap() + e["fn"].as_u64().unwrap());
        let recall = a_pos as f64 / e_pos as f64;
        assert!((bound - 2.0 * recall / (1.0 + recall)).abs() < 1e-12 && bound >= e["f1"].as_f64().unwrap() && bound < 1.0, "{r}");
        let d = &r["detection"];
        assert_eq!(d[0]["camera"], r["pair"][0]);
        let (rec, prec) = (d[0]["recall"].as_f64().unwrap(), d[0]["precision"].as_f64().unwrap());
        assert!(rec < 1.0 && rec > 0.8 && prec < 1.0 && prec > 0.8, "{d}");
        assert_eq!(a["f1"], r["f1"], "the top-level scores are association-only");
    }
    // Without --boxes nothing of this appears.
    let (ok, _, err) = mvassoc(&["eval", "--dataset", fx.to_str().unwrap(), "--method", "geometric", "--pairs", "1-4", "--out", out.to_str().unwrap()]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert!(v[0].get("end_to_end").is_none() && v[0].get("detection").is_none());
}

#[test]
fn bad_detection_files_are_one_line_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let boxes = tmp.path().join("boxes");
    write_detections(&boxes);
    let fx = fixture();
    let out = tmp.path().join("eval");
    let run = || mvassoc(&["eval", "--dataset", fx.to_str().unwrap(), "--method", "geometric", "--boxes", boxes.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let c3 = boxes.join("C3.txt");
    let good = std::fs::read_to_string(&c3).unwrap();
    for (text, want) in [("0,-1,1,2,3\n", "C3.txt: line 1: 5 columns"), ("0,-1,1,2,-3,4,0.5\n", "not positive"), ("0,-1,nan,2,3,4,0.5\n", "x is NaN")] {
        std::fs::write(&c3, text).unwrap();
        let (ok, _, err) = run();
        assert!(!ok && err.contains(want) && err.trim_end().lines().count() == 1, "{text}: {err}");
    }
    std::fs::write(&c3, good).unwrap();
    std::fs::write(boxes.join("C9.txt"), "").unwrap();
    let (ok, _, err) = run();
    assert!(!ok && err.contains("C9.txt") && err.contains("camera 9 does not exist"), "{err}");
    std::fs::remove_file(boxes.join("C9.txt")).unwrap();
    std::fs::remove_file(boxes.join("C7.txt")).unwrap();
    let (ok, _, err) = run();
    assert!(!ok && err.contains("C7.txt") && err.contains("missing"), "{err}");
    assert!(!out.join("results.json").exists(), "nothing written on bad input");
}

/// Detections equal to the annotation boxes, with `sources/` giving each
/// box's personID: a correct association scores exactly 1; swapping the
/// sources of two people in one view of one frame costs exactly the pairs
/// those two boxes make with the other views.
#[test]
fn associate_scores_a_correct_association_from_simulated_sources() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = Dataset::open(&fixture(), None).unwrap();
    let boxes = tmp.path().join("boxes");
    std::fs::create_dir_all(boxes.join("sources")).unwrap();
    let first = ds.frames[0];
    let ann0 = ds.annotations(first).unwrap();
    // Two people of camera 1 in the first frame, whose sources are swapped.
    let in_c1 = ann0.boxes_in(CameraIndex(0));
    let (pa, pb) = (ann0.persons[in_c1[0].0].person_id, ann0.persons[in_c1[1].0].person_id);
    let write = |swap: bool| {
        for c in 0..ds.num_cameras() {
            let (mut text, mut src) = (String::new(), String::new());
            for &f in &ds.frames {
                let ann = ds.annotations(f).unwrap();
                for (p, b) in ann.boxes_in(CameraIndex(c)) {
                    let line = |id: i64| format!("{},{id},{},{},{},{},0.9,-1,-1,-1\n", f.0, b.xmin, b.ymin, b.xmax - b.xmin, b.ymax - b.ymin);
                    text.push_str(&line(-1));
                    let mut id = ann.persons[p].person_id;
                    if swap && c == 0 && f == first {
                        id = if id == pa { pb } else if id == pb { pa } else { id };
                    }
                    src.push_str(&line(id));
                }
            }
            std::fs::write(boxes.join(format!("C{}.txt", c + 1)), text).unwrap();
            std::fs::write(boxes.join(format!("sources/C{}.txt", c + 1)), src).unwrap();
        }
    };
    let run = |name: &str| -> (serde_json::Value, String) {
        let out = tmp.path().join(name);
        let (ok, _, err) = mvassoc(&[
            "associate", "--dataset", fixture().to_str().unwrap(), "--method", "geometric", "--boxes", boxes.to_str().unwrap(), "--mosaic",
            "none", "--out", out.to_str().unwrap(),
        ]);
        assert!(ok, "{err}");
        let md = std::fs::read_to_string(out.join("metrics.md")).unwrap();
        (serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap(), md)
    };
    write(false);
    let (m, md) = run("right");
    assert!(md.contains("A correct association"), "{md}");
    let right = &m["correct_association"]["pooled"];
    assert_eq!((right["precision"].as_f64(), right["recall"].as_f64()), (Some(1.0), Some(1.0)), "{m}");
    write(true);
    let (m, _) = run("swapped");
    let c = &m["correct_association"]["pooled"];
    // Each of the two boxes pairs with its swapped person's boxes in the views
    // camera 1 overlaps (FPs) and loses its own (FNs).
    let pairs: Vec<usize> = m["pairs"].as_array().unwrap().iter().filter(|p| p[0] == 1).map(|p| p[1].as_u64().unwrap() as usize).collect();
    let seen = |id: i64| pairs.iter().filter(|&&c| ann0.persons.iter().any(|p| p.person_id == id && p.boxes[c - 1].is_some())).count() as u64;
    let k = seen(pa) + seen(pb);
    assert!(k > 0);
    let n = |v: &serde_json::Value, f: &str| v[f].as_u64().unwrap();
    assert_eq!((n(c, "tp"), n(c, "fp"), n(c, "fn")), (n(right, "tp") - k, k, k), "{c} against {right}");
    // A folder without sources/ reports no correct association.
    std::fs::remove_dir_all(boxes.join("sources")).unwrap();
    let (m, md) = run("plain");
    assert!(m.get("correct_association").is_none() && !md.contains("A correct association"));
}
