//! CenterNet against the reference (SPEC §7): the rows TF.js 4.22 (CPU
//! backend) computed for real pedestrian frames (`fixtures/detector/`, written
//! by `tools/detector/reference.mjs`) against this port on the same pixels.
//! Needs the published model (`mvassoc models fetch centernet`, or
//! `MVASSOC_CENTERNET` = its model.json) and the frames (`MVASSOC_DETECTOR_FRAMES`:
//! a folder with `vtest_000.png` ... and `basketball1.png`, which
//! `tools/detector/extract_frames.py` writes from Debian's opencv-doc), so it
//! is ignored in plain `cargo test`; `.ci/run` runs it.

use mvassoc_detect::centernet::{CenterNet, TilePlan, Tiles};
use mvassoc_detect::weights::{ensure, Model};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn model() -> PathBuf {
    std::env::var_os("MVASSOC_CENTERNET")
        .map(PathBuf::from)
        .unwrap_or_else(|| ensure(Model::CenterNet, None).unwrap_or_else(|e| panic!("no CenterNet model and fetching it failed: {e}")))
}

fn frames() -> PathBuf {
    std::env::var_os("MVASSOC_DETECTOR_FRAMES").map(PathBuf::from).expect("MVASSOC_DETECTOR_FRAMES: the folder of the reference frames")
}

fn iou(a: &[f64], b: &[f64]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let i = iw * ih;
    i / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - i)
}

#[test]
#[ignore = "needs the CenterNet model and the reference frames (.ci/run has both)"]
fn person_detections_match_tfjs_on_real_frames() {
    let net = CenterNet::load(&model()).unwrap();
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/detector");
    let (mut found, mut total) = (0usize, 0usize);
    let (mut worst_iou, mut worst_score) = (1.0f64, 0.0f64);
    for name in ["vtest_000", "vtest_100", "vtest_200", "vtest_300", "basketball1"] {
        let f: Value = serde_json::from_str(&std::fs::read_to_string(fixtures.join(format!("centernet_{name}.json"))).unwrap()).unwrap();
        let img = image::open(frames().join(format!("{name}.png"))).unwrap().to_rgb8();
        let rgb_sha = {
            use sha2::{Digest, Sha256};
            Sha256::digest(img.as_raw()).iter().map(|b| format!("{b:02x}")).collect::<String>()
        };
        assert_eq!(rgb_sha, f["image"]["rgb8_sha256"].as_str().unwrap(), "{name}: not the reference's pixels");
        let ours = net.raw(&img).unwrap();
        let theirs: Vec<Vec<f64>> = f["detections_raw"].as_array().unwrap().iter().map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()).collect();
        for t in theirs.iter().filter(|r| r[5] == 0.0 && r[4] > 0.2) {
            total += 1;
            let best = ours
                .iter()
                .map(|o| o.iter().map(|&x| x as f64).collect::<Vec<f64>>())
                .filter(|o| o[5] == 0.0)
                .map(|o| (iou(&o, t), (o[4] - t[4]).abs()))
                .max_by(|a, b| a.0.total_cmp(&b.0));
            if let Some((i, d)) = best {
                worst_iou = worst_iou.min(i);
                worst_score = worst_score.max(d);
            }
            if best.is_some_and(|(i, d)| i >= 0.95 && d <= 1e-3) {
                found += 1;
            } else {
                eprintln!("{name}: reference person {t:?} not found");
            }
        }
    }
    eprintln!("{found} of {total} reference persons found; worst IoU {worst_iou:.6}, worst score difference {worst_score:.2e}");
    assert!(total > 40, "{total} reference persons");
    assert!(found as f64 >= 0.98 * total as f64, "{found} of {total} reference persons found");
}

#[test]
#[ignore = "needs the CenterNet model and the reference frames (.ci/run has both)"]
fn a_person_on_a_tile_border_is_found_once() {
    let net = CenterNet::load(&model()).unwrap();
    // A walking person of vtest.avi frame 0 (the reference's 0.63 detection,
    // 512-input box (333, 139)-(353, 206), in the 768 x 576 frame about
    // (496, 154)-(534, 235)), enlarged 2x onto a plain 1920 x 1080 frame
    // across the right edge of the first 540-px tile (x = 540).
    let src = image::open(frames().join("vtest_000.png")).unwrap().to_rgb8();
    let crop = image::imageops::crop_imm(&src, 486, 144, 58, 101).to_image();
    let person = image::imageops::resize(&crop, 116, 202, image::imageops::FilterType::Triangle);
    let mut frame = image::RgbImage::from_pixel(1920, 1080, image::Rgb([118, 116, 110]));
    let (px, py) = (540 - 58, 300);
    image::imageops::overlay(&mut frame, &person, px as i64, py as i64);
    let plan = TilePlan::of(1920, 1080, Tiles::Auto, 512);
    assert_eq!(plan.tile, Some(540));
    let truth = [px as f64 + 20.0, py as f64 + 20.0, px as f64 + 96.0, py as f64 + 182.0];
    let dets = net.detect_tiled(&frame, &plan, 0.3).unwrap();
    let near: Vec<_> = dets.iter().filter(|d| iou(&[d.x0, d.y0, d.x1, d.y1], &truth) > 0.3).collect();
    assert_eq!(near.len(), 1, "the person is found once: {dets:?}");
    // Each tile alone: the tile the border cuts sees part of the person.
    let left = image::imageops::crop_imm(&frame, 0, 0, 540, 540).to_image();
    let cut = net.detect(&left, &[0], 0.3).unwrap();
    assert!(cut.iter().any(|d| d.x1 >= 537.0 && iou(&[d.x0, d.y0, d.x1, d.y1], &truth) > 0.1), "the first tile cuts the person: {cut:?}");
    assert!(near[0].x1 > 545.0, "the merged box is the whole person, not the cut one: {near:?}");
}
