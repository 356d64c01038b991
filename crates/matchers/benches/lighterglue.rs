//! Wall and CPU time per iteration of XFeat + LighterGlue on the two 1280x720 colour images
//! that tools/lighterglue_bench.py writes (and times with the PyTorch reference), so both
//! sides read the same pixels. Usage:
//! `python3 tools/lighterglue_bench.py` first, then
//! `cargo bench -p mvassoc-matchers --bench lighterglue -- [iters]`
//! (folder: `$MVASSOC_LIGHTERGLUE_BENCH_DIR`, else `target/lighterglue-bench`; needs both
//! cached weights, `mvassoc models fetch xfeat` and `... xfeat-lighterglue`).
//! `MVASSOC_TRACE=debug` prints the time of every LightGlue layer and its parts on stderr.
use std::path::{Path, PathBuf};

use candle_core::Device;

#[path = "timing/mod.rs"]
mod timing;
use timing::{time, trace_from_env};
use mvassoc_matchers::lightglue::xfeat_lighterglue::{XFeatLighterGlue, XFeatLighterGlueConfig};
use mvassoc_matchers::lightglue::{LightGlueConfig, Points};
use mvassoc_matchers::Matcher;



fn bench_dir() -> PathBuf {
    match std::env::var_os("MVASSOC_LIGHTERGLUE_BENCH_DIR").filter(|v| !v.is_empty()) {
        Some(d) => d.into(),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/lighterglue-bench"),
    }
}

fn main() {
    trace_from_env();
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let iters: usize = args.first().and_then(|v| v.parse().ok()).unwrap_or(10);
    let (Some(xw), Some(gw)) = (mvassoc_matchers::weights::cached_xfeat(None), mvassoc_matchers::weights::cached_lighterglue(None)) else {
        eprintln!("no cached XFeat or LighterGlue weights (mvassoc models fetch xfeat / xfeat-lighterglue); nothing to do");
        return;
    };
    let dir = bench_dir();
    if !dir.join("a.png").is_file() {
        eprintln!("no {} (run tools/lighterglue_bench.py first); nothing to do", dir.join("a.png").display());
        return;
    }
    let mut m = XFeatLighterGlue::load(&xw, &gw, XFeatLighterGlueConfig::default(), &Device::Cpu).unwrap();
    let load = |n: &str| m.input(&image::open(dir.join(n)).unwrap().to_rgb8());
    let (a, b) = (load("a.png"), load("b.png"));
    let (fa, fb) = m.xfeat().detect_and_compute_pair(&a, &b, 4096, None).unwrap();
    println!("keypoints: {} / {}", fa.keypoints.len(), fb.keypoints.len());
    time("detect_describe_pair_top4096", iters, || {
        let (fa, fb) = m.xfeat().detect_and_compute_pair(&a, &b, 4096, None).unwrap();
        fa.keypoints.len() + fb.keypoints.len()
    });
    let glue = |m: &XFeatLighterGlue| {
        m.lightglue()
            .match_features(
                Points { keypoints: &fa.keypoints, descriptors: &fa.descriptors, size: a.dimensions() },
                Points { keypoints: &fb.keypoints, descriptors: &fb.descriptors, size: b.dimensions() },
            )
            .unwrap()
            .matches
            .len()
    };
    time("lighterglue_only", iters, || glue(&m));
    time("xfeat_lighterglue_pair", iters, || m.match_pair(&a, &b, None).unwrap().len());
    m.set_lightglue_config(LightGlueConfig::default().exact()).unwrap();
    time("lighterglue_only_no_pruning", iters, || glue(&m));
}
