//! Fuzz suite of the command line's value parsers that live in the binary
//! (issue 15, item 1): `--pairs` (`PairsArg`, `parse_pairs`), `--pair`
//! (`parse_pair`) and `--levels` (`parse_levels`) are not library functions,
//! so they are driven through `mvassoc` itself, together with `--frames` and
//! `--size` on the same command lines. Every case must end (within the
//! harness's time limit) with a clean refusal: exit status 1 or 2, no panic,
//! `error: ` first; status-1 errors on one line when the values have no line
//! breaks. The library parsers themselves (`select_frames`, `ImageSize`,
//! `CalibrationError`, `Method`) have their own targets in
//! `crates/datasets/tests/fuzz.rs` and `crates/pipeline/tests/fuzz_cache.rs`.
//!
//! `cargo test` runs a fixed-seed slice; the long run is
//! `MVASSOC_FUZZ_CASES=10000 cargo test --release -p mvassoc --test fuzz_cli`
//! (cases per target; see BENCHMARKS.md, "Fuzzing (issue 15)").

#[path = "../../datasets/tests/fuzz_support/mod.rs"]
mod fuzz_support;

use fuzz_support::{fuzz, value_string, Outcome};
use mvassoc_datasets::Dataset;
use mvassoc_geometry::ImageSize;
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const PAIR_TOKENS: &[&str] = &[
    "1", "4", "7", "8", "0", "-", ",", ":", " ", "paper", "all", "1-4", "1,6", "4:7", "18446744073709551616", "-1", "+2",
    "x", "é", "\n", "\t", "PAPER", "١",
];
const FRAME_TOKENS: &[&str] = &["0", "5", "195", "-", ",", "first:", "4294967296", " ", "x", "\n", "1", "0-5"];
const SIZE_TOKENS: &[&str] = &["1280", "720", "x", "X", "0", "-1", "4294967296", " ", "1x1", "\n"];
const LEVEL_TOKENS: &[&str] = &["0", "0.25", "5", "90", "91", "NaN", "inf", "-1", ":", ",", " ", "1e999", "\n", "x"];

/// One command line: which subcommand, and its values.
#[derive(Clone, Debug)]
enum CliCase {
    /// `eval --pairs=P [--frames=F] [--size=S] --ground-gate 0`: the invalid
    /// gate stops a run whose other values were all accepted, before any work.
    Eval { pairs: String, frames: Option<String>, size: Option<String> },
    /// `homography --pair=P [--size=S]` on a missing dataset.
    Homography { pair: String, size: Option<String> },
    /// `robustness --levels=L` on a missing dataset.
    Robustness { levels: String },
}

/// Well-formed lists of mostly valid items (`A-B,C:D`, `0.25:5,1:20`), so
/// that cases get past the first check; joined by `,`.
fn list(item: impl Strategy<Value = String>) -> impl Strategy<Value = String> {
    proptest::collection::vec(item, 1..5).prop_map(|v| v.join(","))
}

fn pair_item(seps: &'static [&'static str]) -> impl Strategy<Value = String> {
    let n = prop_oneof![8 => 1..=7u64, 1 => Just(0u64), 1 => 8..=9u64, 1 => any::<u64>()];
    (n.clone(), proptest::sample::select(seps), n, proptest::bool::weighted(0.1))
        .prop_map(|(a, sep, b, pad)| if pad { format!(" {a} {sep} {b} ") } else { format!("{a}{sep}{b}") })
}

fn cli_case() -> impl Strategy<Value = CliCase> {
    let opt = |s: &'static [&'static str], p| proptest::option::weighted(p, value_string(s));
    let pairs = prop_oneof![3 => list(pair_item(&["-", ":"])), 1 => value_string(PAIR_TOKENS)];
    let pair = prop_oneof![3 => pair_item(&[",", "-"]), 1 => value_string(PAIR_TOKENS)];
    let level = (0..4u8, 0..4u8).prop_map(|(d, c)| format!("{}:{}", ["0", "0.25", "1", "95"][d as usize], ["0", "5", "20", "-1"][c as usize]));
    let levels = prop_oneof![3 => list(level), 1 => value_string(LEVEL_TOKENS)];
    prop_oneof![
        3 => (pairs, opt(FRAME_TOKENS, 0.5), opt(SIZE_TOKENS, 0.3))
            .prop_map(|(pairs, frames, size)| CliCase::Eval { pairs, frames, size }),
        2 => (pair, opt(SIZE_TOKENS, 0.3)).prop_map(|(pair, size)| CliCase::Homography { pair, size }),
        1 => levels.prop_map(|levels| CliCase::Robustness { levels }),
    ]
}

fn mini() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-mini")
}

/// Runs `mvassoc` with `args`; stderr goes to a file (a pipe could fill and
/// stall the child). `None` when it ran past `limit` (then killed).
fn run(args: &[String], scratch: &Path, limit: Duration) -> Option<(i32, String)> {
    let err_path = scratch.join("stderr");
    let err = std::fs::File::create(&err_path).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_mvassoc"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::from(err))
        .spawn()
        .unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let stderr = String::from_utf8_lossy(&std::fs::read(&err_path).unwrap()).into_owned();
    Some((status.code().unwrap_or(-1), stderr))
}

#[test]
fn fuzz_cli_values() {
    let scratch = tempfile::tempdir().unwrap();
    let missing = scratch.path().join("no-dataset");
    let out = scratch.path().join("out");
    let ds = Dataset::open(&mini(), None).unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    fuzz("cli", 250, cli_case(), |case: &CliCase| {
        let mut args: Vec<String>;
        let values: Vec<&String>;
        match case {
            CliCase::Eval { pairs, frames, size } => {
                args = ["eval", "--dataset", &s(&mini()), "--method", "geometric", "--ground-gate", "0", "--out", &s(&out)]
                    .map(String::from)
                    .to_vec();
                args.push(format!("--pairs={pairs}"));
                args.extend(frames.iter().map(|f| format!("--frames={f}")));
                args.extend(size.iter().map(|v| format!("--size={v}")));
                values = [Some(pairs), frames.as_ref(), size.as_ref()].into_iter().flatten().collect();
            }
            CliCase::Homography { pair, size } => {
                args = ["homography", "--dataset", &s(&missing)].map(String::from).to_vec();
                args.push(format!("--pair={pair}"));
                args.extend(size.iter().map(|v| format!("--size={v}")));
                values = [Some(pair), size.as_ref()].into_iter().flatten().collect();
            }
            CliCase::Robustness { levels } => {
                args = ["robustness", "--dataset", &s(&missing), "--out", &s(&out)].map(String::from).to_vec();
                args.push(format!("--levels={levels}"));
                values = vec![levels];
            }
        }
        // The process's own limit is above the harness's per-case limit, so
        // that a slow child fails the case as a hang rather than being killed.
        let Some((code, stderr)) = run(&args, scratch.path(), Duration::from_secs(10)) else {
            return Err("mvassoc ran for over 10 s".into());
        };
        if stderr.contains("panicked") || stderr.contains("RUST_BACKTRACE") {
            return Err(format!("mvassoc panicked: {stderr}"));
        }
        if code != 1 && code != 2 {
            return Err(format!("exit status {code} (expected a refusal, 1 or 2): {stderr}"));
        }
        if !stderr.starts_with("error: ") {
            return Err(format!("stderr does not start with 'error: ': {stderr:?}"));
        }
        let plain = values.iter().all(|v| !v.contains(['\n', '\r']));
        if code == 1 && plain && stderr.trim_end().lines().count() != 1 {
            return Err(format!("a run-time error on more than one line: {stderr:?}"));
        }
        // An eval stopped by the gate accepted the other values: the library
        // parsers must accept them too.
        if let CliCase::Eval { frames, size, .. } = case {
            if stderr.contains("--ground-gate 0 is out of range") {
                if let Some(f) = frames {
                    ds.select_frames(f).map_err(|e| format!("mvassoc accepted --frames={f:?}, select_frames refuses: {e}"))?;
                }
                if let Some(v) = size {
                    v.parse::<ImageSize>().map_err(|e| format!("mvassoc accepted --size={v:?}, ImageSize refuses: {e}"))?;
                }
                return Ok(Outcome::Valid);
            }
        }
        Ok(Outcome::Refused(stderr.lines().next().unwrap_or("").to_string()))
    });
}
