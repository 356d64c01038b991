//! XFeat timings on two 1280x720 images (the test fixtures resized), CPU.
//!
//! `cargo bench -p mvassoc-matchers --bench xfeat` (needs the cached weights;
//! see BENCHMARKS.md "## XFeat" for the PyTorch counterpart tools/xfeat_bench.py).

use std::path::PathBuf;

use candle_core::Device;
use criterion::{criterion_group, criterion_main, Criterion};
use mvassoc_matchers::xfeat::{XFeat, XFeatConfig, XFeatMode};

fn image(name: &str) -> mvassoc_matchers::MatcherImage {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/matchers/xfeat").join(name);
    let g = image::open(p).expect("fixture").to_luma8();
    mvassoc_matchers::MatcherImage::from_gray(&image::imageops::resize(&g, 1280, 720, image::imageops::FilterType::Triangle))
}

fn bench(c: &mut Criterion) {
    let Some(w) = mvassoc_matchers::weights::cached_xfeat(None) else {
        eprintln!("no cached XFeat weights; run `mvassoc models fetch xfeat` first");
        return;
    };
    let a = image("astronaut_a.png");
    let b = image("astronaut_b.png");
    let sparse = XFeat::load(&w, XFeatConfig::with_mode(XFeatMode::Sparse), &Device::Cpu).unwrap();
    let star = XFeat::load(&w, XFeatConfig::with_mode(XFeatMode::SemiDense), &Device::Cpu).unwrap();
    let mut g = c.benchmark_group("xfeat_1280x720");
    g.sample_size(10);
    let only = std::env::var("MVASSOC_XFEAT_BENCH_ONLY").unwrap_or_default();
    if only.is_empty() || only == "sparse" {
        g.bench_function("sparse_detect_describe_pair_top4096", |bch| {
            bch.iter(|| {
                let (fa, fb) = sparse.detect_and_compute_pair(&a, &b, 4096, None).unwrap();
                (fa.keypoints.len(), fb.keypoints.len())
            })
        });
        g.bench_function("sparse_match_pair_top4096", |bch| bch.iter(|| sparse.match_sparse(&a, &b, None).unwrap().len()));
    }
    if only.is_empty() || only == "semidense" {
        g.bench_function("semidense_xfeat_star_pair_top4096", |bch| bch.iter(|| star.match_semidense(&a, &b, None).unwrap().len()));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
