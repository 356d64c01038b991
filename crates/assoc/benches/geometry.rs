//! The calibrated parts of the pipeline on WILDTRACK's real cameras:
//! - the paper's homography for one pair (691,200 grid points lifted to
//!   100 cm, projected into both cameras at 1280x720, RANSAC + refit);
//! - geometric association and scoring of 400 frames x 8 paper pairs.
//!
//! `cargo bench -p mvassoc-assoc --bench geometry`

use criterion::{criterion_group, criterion_main, Criterion};
use mvassoc_assoc::geometric::{evaluate_pair, GeometricParams};
use mvassoc_assoc::report::paper_pairs;
use mvassoc_datasets::scene::{annotate, random_cylinders};
use mvassoc_datasets::{load_cameras, CameraIndex, DatasetDescription, DatasetKind, FrameAnnotations, FrameId};
use mvassoc_geometry::{paper_homography, ImageSize};
use std::path::PathBuf;

fn bench(c: &mut Criterion) {
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let calib = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-calibrations");
    let cams = load_cameras(&calib, &desc).unwrap();
    let size = ImageSize::new(1280, 720);
    let (a, b) = (cams[0].scaled_to(size), cams[3].scaled_to(size));
    let grid = desc.grid_points();
    c.bench_function("paper_homography_pair_1_4_1280x720", |bench| {
        bench.iter(|| paper_homography(&a, &b, &grid, 100.0, 10.0).unwrap())
    });

    let frames: Vec<FrameAnnotations> = (0..400)
        .map(|f| FrameAnnotations {
            frame: FrameId(5 * f as u32),
            persons: annotate(&desc, &cams, &random_cylinders(&desc, 20, 100.0, f)),
        })
        .collect();
    let pairs: Vec<_> = paper_pairs()
        .into_iter()
        .map(|p| (CameraIndex::from_one_based(p[0]).unwrap(), CameraIndex::from_one_based(p[1]).unwrap()))
        .collect();
    let mut group = c.benchmark_group("geometric_eval");
    group.sample_size(20);
    group.bench_function("400_frames_x_8_pairs", |bench| {
        bench.iter(|| {
            pairs.iter().map(|&p| evaluate_pair(&desc, &cams, &frames, p, GeometricParams::default()).scores.f1).sum::<f64>()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
