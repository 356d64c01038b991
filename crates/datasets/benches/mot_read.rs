//! Reading detector boxes (issue 11 goal: a 400-frame, 7-camera MOT file set
//! in at most 0.2 s): `Detections::read_dir` on 7 MOTChallenge files of 400
//! frames x 25 boxes each (70,000 lines, written once to a temporary folder;
//! the page cache is warm after the first read).
//!
//! `cargo bench -p mvassoc-datasets --bench mot_read`

use criterion::{criterion_group, criterion_main, Criterion};
use mvassoc_datasets::Detections;
use std::fmt::Write;

const CAMERAS: usize = 7;
const FRAMES: u32 = 400;
const BOXES: u32 = 25;

fn write_set(dir: &std::path::Path) -> u64 {
    let mut bytes = 0;
    for c in 1..=CAMERAS {
        let mut text = String::new();
        for f in 0..FRAMES {
            for k in 0..BOXES {
                // Detector-like values: sub-pixel corners, varied sizes and confidences.
                let x = 17.25 + ((f * 37 + k * 211 + c as u32 * 13) % 1800) as f64 + 0.125 * k as f64;
                let y = 100.5 + ((f * 11 + k * 97) % 700) as f64;
                let (w, h) = (30.0 + (k % 7) as f64 * 9.5, 80.0 + (k % 11) as f64 * 17.25);
                let conf = 0.3 + 0.7 * ((f + k) % 100) as f64 / 100.0;
                writeln!(text, "{},-1,{x:.2},{y:.2},{w:.2},{h:.2},{conf:.4},-1,-1,-1", 5 * f).unwrap();
            }
        }
        bytes += text.len() as u64;
        std::fs::write(dir.join(format!("C{c}.txt")), text).unwrap();
    }
    bytes
}

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let bytes = write_set(dir.path());
    let d = Detections::read_dir(dir.path(), CAMERAS, 0.0).unwrap();
    let n: usize = d.per_camera.iter().map(|m| m.values().map(Vec::len).sum::<usize>()).sum();
    assert_eq!(n, CAMERAS * (FRAMES * BOXES) as usize);
    eprintln!("{CAMERAS} files, {n} detections, {:.1} MB", bytes as f64 / 1e6);
    let mut g = c.benchmark_group("mot_read");
    g.sample_size(20);
    g.bench_function("read_dir_400_frames_7_cameras_25_boxes", |b| b.iter(|| Detections::read_dir(dir.path(), CAMERAS, 0.0).unwrap()));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
