//! LoFTR timing on the inputs of `tools/loftr_bench.py --prepare` (random full outdoor weights,
//! same images, masks and boxes as the kornia timing). Not a criterion bench: one LoFTR pair at
//! 1280x720 takes seconds, so it runs a few timed calls per configuration and prints JSON.
//!
//!   cargo bench -p mvassoc-matchers --bench loftr -- --size 1280x720 --mode full --runs 2
//!   inputs: --dir DIR, else $MVASSOC_LOFTR_BENCH_DIR, else target/loftr-bench (where
//!           `tools/loftr_bench.py --prepare` writes them by default)
//!   modes: full (match_pair, no masks), masked (match_pair with the overlap masks),
//!          assoc (match_pair_in_boxes: masks and the 20 person boxes of view a),
//!          pipeline (match_pair_for_boxes, what `mvassoc eval` calls: masks, and the same 20
//!          boxes standing for the boxes of view a and of view b)
//!   stage times: MVASSOC_TRACE=info (or debug) prints the matcher's tracing spans on stderr

#[path = "timing/mod.rs"]
mod timing;
use timing::trace_from_env;
use std::path::Path;
use std::time::Instant;

use candle_core::Device;
use mvassoc_matchers::loftr::{Loftr, LoftrConfig};
use mvassoc_matchers::{Mask, Matcher, MatcherImage, PixelBox};

fn mask(p: &Path) -> Mask {
    let g = image::open(p).unwrap().to_luma8();
    Mask { width: g.width(), height: g.height(), data: g.as_raw().iter().map(|&v| v > 127).collect() }
}

/// `$MVASSOC_LOFTR_BENCH_DIR`, else `target/loftr-bench` of the workspace.
fn bench_dir() -> std::path::PathBuf {
    match std::env::var_os("MVASSOC_LOFTR_BENCH_DIR").filter(|v| !v.is_empty()) {
        Some(d) => d.into(),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/loftr-bench"),
    }
}

fn main() {
    trace_from_env();
    let args: Vec<String> = std::env::args().collect();
    let arg = |k: &str, d: &str| -> String {
        args.iter().position(|a| a == k).and_then(|i| args.get(i + 1)).cloned().unwrap_or_else(|| d.to_string())
    };
    let dir = match args.iter().position(|a| a == "--dir").and_then(|i| args.get(i + 1)) {
        Some(d) => std::path::PathBuf::from(d),
        None => bench_dir(),
    };
    let size = arg("--size", "640x480");
    let mode = arg("--mode", "full");
    let runs: usize = arg("--runs", "2").parse().unwrap();
    let weights = dir.join("loftr_outdoor_random.pt");
    if !weights.exists() {
        eprintln!("no {} (run tools/loftr_bench.py --prepare); nothing to do", weights.display());
        return;
    }
    let mut cfg = LoftrConfig::default();
    if let Some(t) = args.iter().position(|a| a == "--thr").and_then(|i| args.get(i + 1)) {
        cfg.match_coarse.thr = t.parse().unwrap();
    }
    let model = Loftr::load(&weights, cfg, &Device::Cpu).unwrap();
    // grayscale PNGs (tools/loftr_bench.py feeds kornia the same `uint8 / 255`)
    let a = MatcherImage::from_gray(&image::open(dir.join(format!("a_{size}.png"))).unwrap().to_luma8());
    let b = MatcherImage::from_gray(&image::open(dir.join(format!("b_{size}.png"))).unwrap().to_luma8());
    let ma = mask(&dir.join(format!("mask_a_{size}.png")));
    let mb = mask(&dir.join(format!("mask_b_{size}.png")));
    // `[x0, y0, x1, y1]` lists, as tools/loftr_bench.py writes them
    let boxes: Vec<[f64; 4]> =
        serde_json::from_str(&std::fs::read_to_string(dir.join(format!("boxes_{size}.json"))).unwrap()).unwrap();
    let boxes: Vec<PixelBox> = boxes.iter().map(|b| PixelBox { xmin: b[0], ymin: b[1], xmax: b[2], ymax: b[3] }).collect();
    let mut times = vec![];
    let mut n = 0;
    for _ in 0..runs {
        let t = Instant::now();
        let c = match mode.as_str() {
            "full" => model.match_pair(&a, &b, None).unwrap(),
            "masked" => model.match_pair(&a, &b, Some((&ma, &mb))).unwrap(),
            "assoc" => model.match_pair_in_boxes(&a, &b, Some((&ma, &mb)), &boxes).unwrap(),
            "pipeline" => {
                model.match_pair_for_boxes(&a, &b, Some((&ma, &mb)), mvassoc_matchers::BoxesAB { a: &boxes, b: &boxes }).unwrap()
            }
            m => panic!("unknown mode {m}"),
        };
        times.push(t.elapsed().as_secs_f64());
        n = c.len();
    }
    let best = times.iter().cloned().fold(f64::INFINITY, f64::min);
    println!(
        "{{\"impl\": \"candle\", \"size\": \"{size}\", \"mode\": \"{mode}\", \"times_s\": {times:?}, \"best_s\": {best:.3}, \"matches\": {n}}}"
    );
}
