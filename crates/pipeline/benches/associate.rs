//! All cameras at once (docs/METHOD.md §9; issue 12's speed goal: 400 frames x 7
//! views of 25 people in ≤ 5 s after matching). A synthetic dataset of 400
//! frames and 25 people is rendered once (320x180, the annotations are at
//! native 1920x1080), then timed:
//!
//! - `prepare_geometric_21_pairs`: reading the 400 annotation files, the 21
//!   pairs' homographies and overlap masks, the feet and the refinement of every
//!   pair's ground homography (what `associate --method geometric` does before
//!   associating; with a matcher, matching comes on top, and `fused` adds M5's
//!   evidence from the cached correspondences);
//! - `associate`: the multi-view clustering of every frame, ground positions,
//!   tracking, identities and every metric (multi-view and pairwise);
//! - `associate_without_pair_exclusivity`: the same with `--no-pair-exclusivity`.
//!
//! `cargo bench -p mvassoc-pipeline --bench associate`

use criterion::{criterion_group, criterion_main, Criterion};
use indicatif::ProgressBar;
use mvassoc_assoc::global_tracking::TrackerOptions;
use mvassoc_datasets::{CameraIndex, Dataset};
use mvassoc_geometry::ImageSize;
use mvassoc_pipeline::associate::{associate, overlapping_pairs, AssociateOptions};
use mvassoc_pipeline::matching::MatchingOptions;
use mvassoc_pipeline::method::{Config, GroundSettings, Method};
use mvassoc_pipeline::run::{prepare, Prepared, RunSpec};

const FRAMES: usize = 400;

fn spec<'a>(ds: &'a Dataset, pairs: Vec<(CameraIndex, CameraIndex)>) -> RunSpec<'a> {
    let size = ImageSize::new(1280, 720);
    RunSpec {
        dataset: ds,
        pairs,
        frames: ds.frames.clone(),
        size,
        plane_height_cm: 100.0,
        matcher: None,
        matching: MatchingOptions { size, cache: None, remote: None },
        ground: GroundSettings::default(),
        detections: None,
        detection_sources: None,
    }
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut cfg = mvassoc_synth::SynthConfig::new(&root, FRAMES);
    cfg.size = ImageSize::new(320, 180);
    cfg.seed = 6;
    eprintln!("rendering {FRAMES} frames (once) ...");
    mvassoc_synth::render_dataset(&cfg, |_, _| {}).unwrap();
    let ds = Dataset::open(&root, None).unwrap();
    let cams: Vec<CameraIndex> = (0..ds.num_cameras()).map(CameraIndex).collect();
    let pairs = overlapping_pairs(&ds, &cams);
    assert_eq!(pairs.len(), 21);
    let mut g = c.benchmark_group(format!("associate_{FRAMES}x7x25"));
    g.sample_size(10);
    g.bench_function("prepare_geometric_21_pairs", |b| {
        b.iter(|| prepare(&spec(&ds, pairs.clone()), &ProgressBar::hidden()).unwrap())
    });
    let prepared: Prepared = prepare(&spec(&ds, pairs.clone()), &ProgressBar::hidden()).unwrap();
    let opts = AssociateOptions { method: Method::Geometric, cfg: Config::default(), tracker: TrackerOptions::for_units(1.0), pair_exclusivity: true, online: None };
    g.bench_function("associate", |b| b.iter(|| associate(&ds, &prepared, &cams, &opts).unwrap()));
    // The same without each pair's exclusivity (`--no-pair-exclusivity`): what the cap costs.
    let plain = AssociateOptions { pair_exclusivity: false, ..opts };
    g.bench_function("associate_without_pair_exclusivity", |b| b.iter(|| associate(&ds, &prepared, &cams, &plain).unwrap()));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
