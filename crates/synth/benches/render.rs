//! One frame of the default scene (7 cameras, 1920x1080, 25 people):
//! rendering alone, and rendering plus PNG encoding (what `mvassoc synth`
//! does per frame, less the file writes); then the same frame with the
//! MakeHuman people (`--bodies human`; the assets are fetched into the
//! model cache when absent): posing and rendering.

use criterion::{criterion_group, criterion_main, Criterion};
use mvassoc_synth::{render_frame, SynthConfig};
use rayon::prelude::*;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let cfg = SynthConfig::new("unused", 1);
    let scene = cfg.scene().expect("a mannequin scene");
    let cams = cfg.cameras_at_size();
    let mut g = c.benchmark_group("synth");
    g.sample_size(10);
    g.bench_function("frame_7x1920x1080_render", |b| {
        b.iter(|| black_box(render_frame(&cfg, &scene, &cams, 0, false)))
    });
    g.bench_function("frame_7x1920x1080_render_and_png", |b| {
        b.iter(|| {
            let fr = render_frame(&cfg, &scene, &cams, 0, false);
            let sizes: Vec<usize> = fr
                .views
                .par_iter()
                .map(|(_, v)| mvassoc_synth::dataset::encode_png(&v.rgb, std::path::Path::new("bench.png")).unwrap().len())
                .collect();
            black_box(sizes)
        })
    });
    let humans = SynthConfig { bodies: mvassoc_synth::dataset::Bodies::Human, ..cfg.clone() };
    let human_scene = humans.scene().unwrap_or_else(|e| panic!("{e}"));
    g.bench_function("frame_7x1920x1080_render_humans", |b| {
        b.iter(|| black_box(render_frame(&humans, &human_scene, &cams, 0, false)))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
