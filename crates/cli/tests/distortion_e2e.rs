//! Lens distortion end to end (issue 11, item 4): a rig of WILDTRACK's seven
//! cameras with a barrel lens, given as a `cameras.json` (`--calibration`), on
//! a dataset with no `calibrations/` folder whose annotation boxes are the
//! projections of known cylinder people through the distorted cameras (the
//! boxes of the images as given). `eval --method geometric` associates them as
//! well as the same people seen by the undistorted rig, and clearly worse when
//! the distortion is ignored (the same boxes with a pinhole cameras.json)
//! without refinement or with the fixed-scale G (the default's refinement
//! absorbs most of an ignored distortion: F1 0.9987 instead of 1).

use mvassoc_datasets::scene::{annotate, random_cylinders};
use mvassoc_datasets::{load_cameras, write_annotations, write_cameras_json, DatasetDescription, DatasetKind};
use mvassoc_geometry::{Camera, Distortion};
use std::path::{Path, PathBuf};
use std::process::Command;

fn mvassoc(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mvassoc")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

const FRAMES: u64 = 6;

/// A dataset folder with the annotations of `cams` only (no calibrations/).
fn dataset(dir: &Path, cams: &[Camera]) -> PathBuf {
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let ann = dir.join("annotations_positions");
    std::fs::create_dir_all(&ann).unwrap();
    for f in 0..FRAMES {
        let people = random_cylinders(&desc, 20, 100.0, 7000 + f);
        write_annotations(&ann.join(format!("{:08}.json", 5 * f)), &annotate(&desc, cams, &people)).unwrap();
    }
    dir.to_path_buf()
}

fn names() -> Vec<String> {
    (1..=7).map(|i| format!("C{i}")).collect()
}

/// Micro F1 over the pairs of results.json, and the run's stdout.
fn eval(ds: &Path, calibration: &Path, out: &Path, extra: &[&str]) -> f64 {
    let mut args = vec!["eval", "--dataset", s(ds), "--calibration", s(calibration), "--pairs", "paper", "--size", "640x360"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--method", "geometric", "--out", s(out)]);
    let (ok, _, err) = mvassoc(&args);
    assert!(ok, "eval: {err}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let (mut tp, mut fp, mut fn_) = (0.0, 0.0, 0.0);
    for r in v.as_array().unwrap() {
        tp += r["tp"].as_f64().unwrap();
        fp += r["fp"].as_f64().unwrap();
        fn_ += r["fn"].as_f64().unwrap();
    }
    2.0 * tp / (2.0 * tp + fp + fn_)
}

#[test]
fn distorted_rig_associates_as_well_as_the_undistorted_one() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let calib = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-calibrations");
    let pinhole = load_cameras(&calib, &desc).unwrap();
    // A barrel lens: at C1's image corners the feet move by tens of pixels.
    let lens = Distortion::new([-0.32, 0.12, 0.0008, -0.0006, 0.0]).unwrap();
    let distorted: Vec<Camera> = pinhole.iter().map(|c| c.clone().with_distortion(lens).unwrap()).collect();
    let corner = mvassoc_geometry::Pixel::new(40.0, 1040.0);
    let shift = (distorted[0].undistort_pixel(&corner) - corner).norm();
    assert!(shift > 50.0, "the lens moves C1's corner by {shift} px");

    let with_lens = t.join("cameras-distorted.json");
    write_cameras_json(&with_lens, "cm", &names(), &distorted, None).unwrap();
    let without_lens = t.join("cameras-pinhole.json");
    write_cameras_json(&without_lens, "cm", &names(), &pinhole, None).unwrap();
    let ds_distorted = dataset(&t.join("distorted"), &distorted);
    let ds_pinhole = dataset(&t.join("pinhole"), &pinhole);

    // The default method refines each pair's ground homography from the feet,
    // which absorbs much of an ignored distortion; without refinement, and
    // with the fixed-scale G, ignoring it costs clearly.
    for (extra, must_drop) in [(&[][..], false), (&["--no-refine"][..], true), (&["--ground-model", "fixed"][..], true)] {
        let reference = eval(&ds_pinhole, &without_lens, &t.join("out-ref"), extra);
        let modelled = eval(&ds_distorted, &with_lens, &t.join("out-lens"), extra);
        let ignored = eval(&ds_distorted, &without_lens, &t.join("out-ignored"), extra);
        eprintln!("{extra:?}: undistorted rig F1 {reference:.4}, distorted rig modelled {modelled:.4}, distortion ignored {ignored:.4}");
        assert!(modelled >= reference - 0.01, "{extra:?}: {modelled} vs {reference}");
        assert!(ignored <= modelled, "{extra:?}: ignoring the distortion gives {ignored}, modelling it {modelled}");
        if must_drop {
            assert!(ignored < modelled - 0.02, "{extra:?}: ignoring the distortion gives {ignored}, modelling it {modelled}");
        }
    }
}

#[test]
fn a_bad_cameras_json_is_one_line_naming_the_file_and_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let calib = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-calibrations");
    let cams = load_cameras(&calib, &desc).unwrap();
    let ds = dataset(&tmp.path().join("ds"), &cams);
    let json = tmp.path().join("cameras.json");
    write_cameras_json(&json, "cm", &names(), &cams, None).unwrap();
    let text = std::fs::read_to_string(&json).unwrap().replacen("\"rvec\"", "\"R\"", 1);
    std::fs::write(&json, text).unwrap();
    let out = tmp.path().join("out");
    let (ok, _, err) = mvassoc(&["eval", "--dataset", s(&ds), "--calibration", s(&json), "--method", "geometric", "--out", s(&out)]);
    assert!(!ok);
    let line = err.trim();
    assert!(!line.contains('\n') && line.contains("cameras.json") && line.contains("cameras[0].R"), "{err}");
    let missing = tmp.path().join("nope.json");
    let (ok, _, err) = mvassoc(&["eval", "--dataset", s(&ds), "--calibration", s(&missing), "--method", "geometric", "--out", s(&out)]);
    assert!(!ok && err.contains("nope.json") && err.contains("not found"), "{err}");
}
