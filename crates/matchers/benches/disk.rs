//! Wall and CPU time per iteration of DISK + LightGlue on the two 1280x720 colour images
//! that tools/disk_bench.py writes (and times with the PyTorch reference), so both sides
//! read the same pixels. Usage:
//! `python3 tools/disk_bench.py` first, then
//! `cargo bench -p mvassoc-matchers --bench disk -- [iters] [--only-pair | --only-lightglue]`
//! (folder: `$MVASSOC_DISK_BENCH_DIR`, else `target/disk-bench`; needs the cached weights,
//! `mvassoc models fetch disk-lightglue`). `--only-pair` times the whole pair alone (for
//! the peak memory under `/usr/bin/time -v`), `--only-lightglue` the LightGlue stage alone (for
//! profiles).
use std::path::{Path, PathBuf};

#[path = "timing/mod.rs"]
mod timing;
use mvassoc_matchers::lightglue::disk_lightglue::{DiskLightGlue, DiskLightGlueConfig};
use mvassoc_matchers::lightglue::{LightGlueConfig, Points};
use mvassoc_matchers::Matcher;
use timing::time;

fn bench_dir() -> PathBuf {
    match std::env::var_os("MVASSOC_DISK_BENCH_DIR").filter(|v| !v.is_empty()) {
        Some(d) => d.into(),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/disk-bench"),
    }
}

fn main() {
    let all: Vec<String> = std::env::args().skip(1).collect();
    let only_pair = all.iter().any(|a| a == "--only-pair");
    let only_glue = all.iter().any(|a| a == "--only-lightglue");
    let args: Vec<&String> = all.iter().filter(|a| !a.starts_with("--")).collect();
    let iters: usize = args.first().and_then(|v| v.parse().ok()).unwrap_or(5);
    let Some((aw, gw)) = mvassoc_matchers::weights::cached_disk_lightglue(None) else {
        eprintln!("no cached DISK + LightGlue weights (mvassoc models fetch disk-lightglue); nothing to do");
        return;
    };
    let dir = bench_dir();
    if !dir.join("a.png").is_file() {
        eprintln!("no {} (run tools/disk_bench.py first); nothing to do", dir.join("a.png").display());
        return;
    }
    let mut m = DiskLightGlue::load(&aw, &gw, DiskLightGlueConfig::default()).unwrap();
    let load = |n: &str| m.input(&image::open(dir.join(n)).unwrap().to_rgb8());
    let (a, b) = (load("a.png"), load("b.png"));
    if only_pair {
        time("disk_lightglue_pair", iters, || m.match_pair(&a, &b, None).unwrap().len());
        return;
    }
    let extract = |m: &DiskLightGlue| rayon::join(|| m.disk().extract(&a, None).unwrap(), || m.disk().extract(&b, None).unwrap());
    let (fa, fb) = extract(&m);
    println!("keypoints: {} / {}", fa.keypoints.len(), fb.keypoints.len());
    if !only_glue {
        time("disk_extract_pair", iters, || {
            let (fa, fb) = extract(&m);
            fa.keypoints.len() + fb.keypoints.len()
        });
    }
    let glue = |m: &DiskLightGlue| {
        m.lightglue()
            .match_features(
                Points { keypoints: &fa.keypoints, descriptors: &fa.descriptors, size: a.dimensions() },
                Points { keypoints: &fb.keypoints, descriptors: &fb.descriptors, size: b.dimensions() },
            )
            .unwrap()
            .matches
            .len()
    };
    time("lightglue_only", iters, || glue(&m));
    if !only_glue {
        time("disk_lightglue_pair", iters, || m.match_pair(&a, &b, None).unwrap().len());
    }
    m.set_lightglue_config(LightGlueConfig::disk().exact()).unwrap();
    time("lightglue_only_exact", iters, || glue(&m));
}
