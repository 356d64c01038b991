//! The sweep from cached correspondences: 48 configurations x 8 pairs =
//! 384 evaluations over 400 frames (the sweep of docs/METHOD.md §2.2; goal: ≤ 10 s).
//! Each frame has 20 boxes per view and 3000 correspondences, 90% inside boxes.
//! `cargo bench -p mvassoc-pipeline --bench sweep`

use criterion::{criterion_group, criterion_main, Criterion};
use mvassoc_assoc::bayes::BoxedMatches;
use mvassoc_assoc::eval::PairFrame;
use mvassoc_assoc::tracklets::{Tracklets, DEFAULT_MIN_IOU};
use mvassoc_datasets::CameraIndex;
use mvassoc_geometry::{Homography, PixelBox};
use mvassoc_correspondence::Correspondence;
use mvassoc_assoc::ground::Feet;
use mvassoc_assoc::refine::FrameFeet;
use mvassoc_pipeline::method::{Config, GroundSettings, PreparedPair};
use mvassoc_pipeline::sweep::sweep;
use rand::{Rng, SeedableRng};

fn pair(seed: u64, frames: usize) -> PreparedPair {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let h = Homography(nalgebra::Matrix3::identity());
    let mut pfs = Vec::new();
    let mut matches = Vec::new();
    for t in 0..frames {
        let boxes: Vec<PixelBox> = (0..20)
            .map(|k| {
                let x = 60.0 * k as f64 + 2.0 * t as f64;
                PixelBox { xmin: x, ymin: 100.0, xmax: x + 40.0, ymax: 300.0 }
            })
            .collect();
        let corrs: Vec<Correspondence> = (0..3000)
            .map(|_| {
                let (x, y) = (rng.random_range(0.0..1280.0f32), rng.random_range(80.0..330.0f32));
                let off = if rng.random::<f32>() < 0.7 { 0.0 } else { rng.random_range(-200.0..200.0) };
                Correspondence { pa: [x, y], pb: [x + off, y + rng.random_range(-3.0..3.0)], confidence: rng.random() }
            })
            .collect();
        matches.push(BoxedMatches::new(&corrs, &boxes, &boxes, &h));
        let ids: Vec<i64> = (0..20).collect();
        pfs.push(PairFrame { boxes_a: boxes.clone(), boxes_b: boxes, ids_a: ids.clone(), ids_b: ids });
    }
    let tracks = Tracklets::link(&pfs.iter().map(|p| p.boxes_a.clone()).collect::<Vec<_>>(), DEFAULT_MIN_IOU);
    // The sweep evaluates M4/M5 only; the robust ground model is set up but
    // not refined (it does not enter these evaluations).
    let feet: Vec<FrameFeet> =
        pfs.iter().map(|p| FrameFeet { a: Feet::of(&p.boxes_a, 1000.0), b: Feet::of(&p.boxes_b, 1000.0) }).collect();
    let ground = GroundSettings { refine: false, ..GroundSettings::default() };
    let refinement = mvassoc_assoc::refine::unrefined(&h, &feet, &ground.model);
    PreparedPair {
        a: CameraIndex(0),
        b: CameraIndex(3),
        frame_ids: (0..frames as u32).map(|t| 5 * t).collect(),
        ground_d2: pfs.iter().map(|_| vec![f64::INFINITY; 400]).collect(),
        frames: pfs,
        matches,
        tracks_a: tracks.clone(),
        tracks_b: tracks,
        units_per_cm: 1.0,
        feet,
        ground,
        refinement,
        end_to_end_positives: None,
    }
}

fn bench(c: &mut Criterion) {
    let pairs: Vec<PreparedPair> = (0..8).map(|s| pair(s, 400)).collect();
    let mut g = c.benchmark_group("sweep");
    g.sample_size(10);
    g.bench_function("384_evaluations_400_frames", |b| b.iter(|| sweep(&pairs, &Config::default(), &indicatif::ProgressBar::hidden()).len()));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
