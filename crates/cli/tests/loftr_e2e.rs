//! `mvassoc eval --matcher loftr` end to end with the committed random-weight LoFTR (reduced
//! configuration): the flags, the configuration file, LoFTR's box-restricted path in the
//! pipeline (`match_pair_for_boxes`), the cache and its reuse. Random weights find almost no
//! person matches on the synthetic frames, so this tests the plumbing, not accuracy (that is
//! tests/loftr_parity.rs in the matchers crate).

use std::path::{Path, PathBuf};
use std::process::Command;

fn mvassoc(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mvassoc")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/matchers/loftr").join(name)
}

#[test]
fn eval_with_loftr_weights_and_config() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("ds");
    let (ok, _, err) = mvassoc(&["synth", "--bodies", "mannequin", "--out", ds.to_str().unwrap(), "--frames", "2", "--people", "10", "--size", "640x360", "--quiet"]);
    assert!(ok, "synth: {err}");
    let (w, c) = (fixture("loftr_random.pt"), fixture("config.json"));
    let cache = tmp.path().join("cache");
    let out = tmp.path().join("eval");
    let args: Vec<&str> = vec![
        "eval", "--dataset", ds.to_str().unwrap(), "--pairs", "1-4", "--size", "320x180", "--method", "m4",
        "--matcher", "loftr", "--weights", w.to_str().unwrap(), "--loftr-config", c.to_str().unwrap(),
        "--cache-dir", cache.to_str().unwrap(), "--out", out.to_str().unwrap(),
    ];
    let (ok, table, err) = mvassoc(&args);
    assert!(ok, "eval: {err}");
    assert!(err.contains("2 computed, 0 from cache"), "{err}");
    assert!(table.contains("| 1,4 |"), "{table}");
    let results: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(results[0]["frames"], 2);
    let (ok, _, err) = mvassoc(&args);
    assert!(ok, "{err}");
    assert!(err.contains("0 computed, 2 from cache"), "{err}");
    // a bad configuration file is a one-line error naming it
    let bad = tmp.path().join("bad.json");
    std::fs::write(&bad, "{ \"coarse\": 3 }").unwrap();
    let mut a2 = args.clone();
    let k = a2.iter().position(|&x| x == "--loftr-config").unwrap();
    a2[k + 1] = bad.to_str().unwrap();
    let (ok, _, err) = mvassoc(&a2);
    assert!(!ok && err.contains("bad.json") && err.trim().lines().count() == 1, "{err}");
}
