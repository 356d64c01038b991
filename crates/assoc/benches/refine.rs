//! Self-refinement of one pair's ground homography (docs/METHOD.md §6.3) at
//! the size of a real sequence: 400 frames of 25 people on WILDTRACK's
//! cameras 1 and 4 at 1280x720, the calibration 1° / 20 cm off (so the
//! search and the full annealed polish run), and at exact calibration.
//!
//! `cargo bench -p mvassoc-assoc --bench refine`

use criterion::{criterion_group, criterion_main, Criterion};
use mvassoc_assoc::ground::{Feet, GroundModel};
use mvassoc_assoc::refine::{refine, FrameFeet, RefineOptions};
use mvassoc_datasets::scene::random_cylinders;
use mvassoc_datasets::{load_cameras, DatasetDescription, DatasetKind};
use mvassoc_geometry::{perturb_rig, plane_homography, CalibrationError, Camera, ImageSize, PixelBox};
use std::path::PathBuf;

fn frames(desc: &DatasetDescription, a: &Camera, b: &Camera, n: u64) -> Vec<FrameFeet> {
    let focal = |c: &Camera| 0.5 * (c.k[(0, 0)] + c.k[(1, 1)]);
    let boxes = |cam: &Camera, seed: u64| -> Vec<PixelBox> {
        random_cylinders(desc, 25, desc.cm(70.0), seed).iter().filter_map(|c| c.standing_box(cam)).collect()
    };
    (0..n).map(|t| FrameFeet { a: Feet::of(&boxes(a, t), focal(a)), b: Feet::of(&boxes(b, t), focal(b)) }).collect()
}

fn bench(c: &mut Criterion) {
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-calibrations");
    let size = ImageSize::new(1280, 720);
    let cams: Vec<Camera> = load_cameras(&dir, &desc).unwrap().into_iter().map(|c| c.scaled_to(size)).collect();
    let feet = frames(&desc, &cams[0], &cams[3], 400);
    let boxes: usize = feet.iter().map(|f| f.a.len() + f.b.len()).sum();
    eprintln!("400 frames, {boxes} boxes in the two views");
    let off = perturb_rig(&cams, CalibrationError { rotation_deg: 1.0, centre_cm: 20.0 }, 1.0, 0);
    let m = GroundModel::default();
    let opts = RefineOptions::default();
    let mut g = c.benchmark_group("refine_400_frames");
    g.sample_size(10);
    let h_off = plane_homography(&off[0], &off[3], 0.0).unwrap();
    g.bench_function("pair_1_4_calibration_1deg_20cm", |b| b.iter(|| refine(&h_off, &feet, &m, &opts)));
    let h_exact = plane_homography(&cams[0], &cams[3], 0.0).unwrap();
    g.bench_function("pair_1_4_exact_calibration", |b| b.iter(|| refine(&h_exact, &feet, &m, &opts)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
