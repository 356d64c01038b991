//! Bad input gives one clear line on stderr naming the file and the
//! problem, a non-zero exit, and never a panic.

use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures")
}

/// A writable copy of the bundled mini dataset (calibrations + 3 frames).
fn dataset_copy() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    let root = d.path();
    for sub in ["intrinsic_zero", "extrinsic"] {
        let dst = root.join("calibrations").join(sub);
        std::fs::create_dir_all(&dst).unwrap();
        for e in std::fs::read_dir(fixture().join("wildtrack-calibrations").join(sub)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), dst.join(e.file_name())).unwrap();
        }
    }
    let ann = root.join("annotations_positions");
    std::fs::create_dir_all(&ann).unwrap();
    for f in ["00000000.json", "00000005.json", "00000010.json"] {
        std::fs::copy(fixture().join("wildtrack-mini/annotations_positions").join(f), ann.join(f)).unwrap();
    }
    d
}

fn run(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mvassoc")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn eval(ds: &Path, out: &Path) -> (bool, String, String) {
    run(&["eval", "--dataset", ds.to_str().unwrap(), "--method", "geometric", "--pairs", "1-4", "--out", out.to_str().unwrap()])
}

/// Asserts a clean failure whose one-line message contains every `needle`.
fn assert_clean_failure((ok, _, err): (bool, String, String), needles: &[&str]) {
    assert!(!ok, "expected failure, stderr: {err}");
    assert!(!err.contains("panicked"), "panic: {err}");
    let lines: Vec<_> = err.lines().collect();
    assert_eq!(lines.len(), 1, "one line: {err}");
    assert!(lines[0].starts_with("error: "), "{err}");
    for n in needles {
        assert!(err.contains(n), "'{n}' not in: {err}");
    }
}

#[test]
fn the_mini_dataset_evaluates() {
    let ds = dataset_copy();
    let out = ds.path().join("out");
    let (ok, table, err) = eval(ds.path(), &out);
    assert!(ok, "{err}");
    assert!(table.contains("| 1,4 |"), "{table}");
    let results: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(results[0]["pair"], serde_json::json!([1, 4]));
    assert_eq!(results[0]["frames"], 3);
    assert!(results[0]["f1"].as_f64().unwrap() > 0.9);
    for key in ["tp", "fp", "fn", "precision", "recall", "method", "parameters", "per_frame"] {
        assert!(results[0].get(key).is_some(), "results.json lacks {key}");
    }
    assert!(out.join("table.md").is_file());
}

#[test]
fn missing_dataset_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("no-such-dataset");
    let (out, name) = (tmp.path().join("out"), missing.to_str().unwrap());
    assert_clean_failure(eval(&missing, &out), &[name, "not found"]);
}

#[test]
fn missing_camera_calibration() {
    let ds = dataset_copy();
    std::fs::remove_file(ds.path().join("calibrations/extrinsic/extr_IDIAP2.xml")).unwrap();
    assert_clean_failure(eval(ds.path(), &ds.path().join("o")), &["extr_IDIAP2.xml", "missing", "C6"]);
}

#[test]
fn malformed_xml() {
    let ds = dataset_copy();
    std::fs::write(ds.path().join("calibrations/intrinsic_zero/intr_CVLab3.xml"), "<opencv_storage><camera_matrix>").unwrap();
    assert_clean_failure(eval(ds.path(), &ds.path().join("o")), &["intr_CVLab3.xml", "malformed XML"]);
}

#[test]
fn nan_in_calibration() {
    let ds = dataset_copy();
    std::fs::write(
        ds.path().join("calibrations/extrinsic/extr_CVLab2.xml"),
        "<?xml version=\"1.0\"?><opencv_storage><rvec>1 nan 0</rvec><tvec>0 0 1</tvec></opencv_storage>",
    )
    .unwrap();
    assert_clean_failure(eval(ds.path(), &ds.path().join("o")), &["extr_CVLab2.xml", "rvec"]);
}

#[test]
fn malformed_and_empty_annotations() {
    let ds = dataset_copy();
    let f = ds.path().join("annotations_positions/00000005.json");
    std::fs::write(&f, "[{\"personID\": 3,").unwrap();
    assert_clean_failure(eval(ds.path(), &ds.path().join("o")), &["00000005.json", "malformed"]);
    std::fs::write(&f, "").unwrap();
    assert_clean_failure(eval(ds.path(), &ds.path().join("o")), &["00000005.json", "empty"]);
}

#[test]
fn inverted_box() {
    let ds = dataset_copy();
    std::fs::write(
        ds.path().join("annotations_positions/00000010.json"),
        r#"[{"personID":4,"positionID":10,"views":[{"viewNum":0,"xmin":100,"ymin":10,"xmax":50,"ymax":90}]}]"#,
    )
    .unwrap();
    assert_clean_failure(eval(ds.path(), &ds.path().join("o")), &["00000010.json", "xmax < xmin", "person 4"]);
}

#[test]
fn no_frames_or_bad_pairs() {
    let ds = dataset_copy();
    let p = ds.path().to_str().unwrap();
    let o = ds.path().join("o");
    let o = o.to_str().unwrap();
    assert_clean_failure(run(&["eval", "--dataset", p, "--method", "geometric", "--pairs", "1-4", "--frames", "500-900", "--out", o]), &["--frames", "names no frame"]);
    assert_clean_failure(run(&["eval", "--dataset", p, "--pairs", "1-9", "--out", o]), &["camera 9 does not exist"]);
    std::fs::remove_dir_all(ds.path().join("annotations_positions")).unwrap();
    std::fs::create_dir_all(ds.path().join("annotations_positions")).unwrap();
    assert_clean_failure(run(&["eval", "--dataset", p, "--method", "geometric", "--pairs", "1-4", "--out", o]), &["no frame has annotations"]);
}

#[test]
fn degenerate_homography() {
    let ds = dataset_copy();
    let p = ds.path().to_str().unwrap();
    // A plane far above every camera: no grid point is visible in both views.
    assert_clean_failure(
        run(&["homography", "--dataset", p, "--pair", "1,4", "--plane-height-cm", "100000"]),
        &["pair (1,4)", "do not overlap"],
    );
}

#[test]
fn project_and_homography_print_numbers() {
    let ds = dataset_copy();
    let p = ds.path().to_str().unwrap();
    let (ok, out, err) = run(&["project", "--dataset", p, "--camera", "1", "--world", "0,0,0"]);
    assert!(ok, "{err}");
    let uv: Vec<f64> = out.split_whitespace().map(|t| t.parse().unwrap()).collect();
    assert_eq!(uv.len(), 2);
    let (ok, out, err) = run(&["homography", "--dataset", p, "--pair", "1,4", "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["h"].as_array().unwrap().len(), 9);
    assert!(v["max_difference_px"].as_f64().unwrap() < 0.01);
    assert_clean_failure(run(&["project", "--dataset", p, "--camera", "8", "--world", "0,0,0"]), &["camera 8"]);
}
