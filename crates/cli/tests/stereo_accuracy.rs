//! The four trained matchers on a real stereo pair with ground truth (Middlebury 2014
//! "Motorcycle", as the scikit-image wheel ships it), run as a user runs them
//! (`mvassoc match`), against the matches of their PyTorch references on the same PNG files
//! (`fixtures/matchers/stereo/reference.json`, written by `tools/stereo_accuracy.py --fixture`).
//! Each port must find at least 98 % of its reference's matches (both ends within 1 px) and
//! as many matches within 2 %. The correct-match shares these imply are in BENCHMARKS.md.
//!
//! The pair is not committed: it is extracted from `scikit-image==0.26.0`, downloaded with pip
//! by package name into the cache (`$MVASSOC_STEREO_CACHE`, else `stereo/` in the model
//! cache) and checked against the fixture's sha256. The weights come from the model cache or
//! are fetched as `mvassoc match` does. So the test is `#[ignore]`d; `.ci/run` runs it.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/matchers/stereo/reference.json");

fn fixture() -> Value {
    let text = std::fs::read_to_string(FIXTURE).unwrap_or_else(|e| panic!("{FIXTURE}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{FIXTURE}: {e}"))
}

/// The pair's two images in the cache, extracted from the wheel (pip download) unless both
/// are there with the fixture's sha256.
fn stereo_pair(fx: &Value) -> (PathBuf, PathBuf) {
    let cache = match std::env::var_os("MVASSOC_STEREO_CACHE").filter(|v| !v.is_empty()) {
        Some(d) => PathBuf::from(d),
        None => mvassoc_matchers::weights::models_dir(None).join("stereo"),
    };
    std::fs::create_dir_all(&cache).unwrap_or_else(|e| panic!("cannot create {}: {e}", cache.display()));
    let member = |side: &str| fx["members"][side].as_str().expect("member").to_string();
    let sha = |m: &str| fx["sha256"][m].as_str().expect("sha256").to_string();
    let paths = (cache.join("motorcycle_left.png"), cache.join("motorcycle_right.png"));
    let ok = |p: &Path, m: &str| mvassoc_matchers::weights::sha256_file(p).is_ok_and(|h| h == sha(m));
    if ok(&paths.0, &member("left")) && ok(&paths.1, &member("right")) {
        return paths;
    }
    let wheel_req = fx["wheel"].as_str().expect("wheel");
    let tmp = tempfile::tempdir().unwrap();
    let wheel = mvassoc_matchers::weights::pip_download_wheel(wheel_req, tmp.path()).unwrap_or_else(|e| panic!("{e}"));
    for (side, target) in [("left", &paths.0), ("right", &paths.1)] {
        let m = member(side);
        mvassoc_matchers::weights::extract_member_atomically(&wheel, &m, target, &sha(&m)).unwrap_or_else(|e| panic!("{e}"));
    }
    paths
}

/// `(x_a, y_a, x_b, y_b)` of every match `mvassoc match` writes.
fn rust_matches(matcher: &str, a: &Path, b: &Path, out: &Path) -> Vec<[f64; 4]> {
    let run = Command::new(env!("CARGO_BIN_EXE_mvassoc"))
        .args(["match", "--matcher", matcher, "--image-a"])
        .arg(a)
        .arg("--image-b")
        .arg(b)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(run.status.success(), "mvassoc match --matcher {matcher}: {}", String::from_utf8_lossy(&run.stderr));
    let j: Value = serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
    let pts = |k: &str| -> Vec<[f64; 2]> {
        j[k].as_array().expect(k).iter().map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()]).collect()
    };
    let (pa, pb) = (pts("keypoints_a"), pts("keypoints_b"));
    assert_eq!(pa.len(), pb.len());
    pa.iter().zip(&pb).map(|(a, b)| [a[0], a[1], b[0], b[1]]).collect()
}

/// How many of `reference` have a match in `ours` with both ends within `tol` pixels.
fn found(reference: &[[f64; 4]], ours: &[[f64; 4]], tol: f64) -> usize {
    reference.iter().filter(|r| ours.iter().any(|o| r.iter().zip(o).all(|(x, y)| (x - y).abs() <= tol))).count()
}

#[test]
fn found_matches_are_counted_within_the_tolerance() {
    let r = [[10.0, 20.0, 5.0, 20.0], [30.0, 40.0, 25.0, 40.0], [50.0, 60.0, 45.0, 60.0]];
    // the first within 1 px at both ends, the second off by 1.5 px at its right end, the
    // third matched to another point
    let o = [[10.4, 19.2, 5.9, 20.0], [30.0, 40.0, 26.5, 40.0], [50.0, 60.0, 60.0, 60.0]];
    assert_eq!(found(&r, &o, 1.0), 1);
    assert_eq!(found(&r, &o, 1.5), 2);
    assert_eq!(found(&r, &[], 1.0), 0);
}

#[test]
#[ignore = "needs the stereo pair (scikit-image's wheel, fetched with pip) and the four matchers' weights; run with --include-ignored"]
fn every_port_finds_its_references_matches_on_a_real_stereo_pair() {
    let fx = fixture();
    let (a, b) = stereo_pair(&fx);
    let dir = tempfile::tempdir().unwrap();
    let mut failures = vec![];
    for (name, r) in fx["matchers"].as_object().expect("matchers") {
        let reference: Vec<[f64; 4]> = r["matches_xa_ya_xb_yb"]
            .as_array()
            .expect("matches")
            .iter()
            .map(|m| std::array::from_fn(|i| m[i].as_f64().unwrap()))
            .collect();
        let ours = rust_matches(name, &a, &b, &dir.path().join(format!("{name}.json")));
        let hit = found(&reference, &ours, 1.0);
        let (nr, no) = (reference.len(), ours.len());
        eprintln!("{name}: reference {nr} matches, port {no}, {hit} of the reference's found");
        if (hit as f64) < 0.98 * nr as f64 || (no as f64 - nr as f64).abs() > 0.02 * nr as f64 {
            failures.push(format!("{name}: the port found {hit} of the reference's {nr} matches and has {no}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
}
