//! CenterNet's speed (BENCHMARKS.md "Person detector"): one 512 x 512
//! inference and one 1920 x 1080 view with the `auto` tiles (the whole image
//! and 15 tiles of 540 px), on the same pseudo-random pixels as
//! `tools/detector/time_tfjs.mjs` (TF.js's reference, timed in the same
//! session by `tools/detector_bench.sh`). The model: `MVASSOC_CENTERNET`, else
//! the model cache (`mvassoc models fetch centernet`).

use criterion::{criterion_group, criterion_main, Criterion};
use mvassoc_detect::centernet::{CenterNet, TilePlan};
use mvassoc_detect::weights::{ensure, Model};
use std::path::PathBuf;

/// The JS script's image: an LCG (seed 1), the top byte of each value.
fn lcg_image(w: u32, h: u32) -> image::RgbImage {
    let mut s: u32 = 1;
    let mut v = Vec::with_capacity((w * h * 3) as usize);
    for _ in 0..w * h * 3 {
        s = s.wrapping_mul(1664525).wrapping_add(1013904223);
        v.push((s >> 24) as u8);
    }
    image::RgbImage::from_raw(w, h, v).expect("sized")
}

fn bench(c: &mut Criterion) {
    let path = std::env::var_os("MVASSOC_CENTERNET").map(PathBuf::from).unwrap_or_else(|| ensure(Model::CenterNet, None).expect("the CenterNet model"));
    let net = CenterNet::load(&path).expect("loads");
    let mut g = c.benchmark_group("centernet");
    g.sample_size(10);
    let small = lcg_image(512, 512);
    g.bench_function("input512", |b| b.iter(|| net.raw(&small).unwrap()));
    let view = lcg_image(1920, 1080);
    let plan = TilePlan::auto(1920, 1080, 512);
    assert_eq!(plan.rects.len(), 16);
    g.bench_function("view1080_auto_tiles", |b| b.iter(|| net.detect_tiled(&view, &plan, 0.2).unwrap()));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
