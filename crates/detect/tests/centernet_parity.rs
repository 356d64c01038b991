//! CenterNet against the reference (SPEC §7): the rows TF.js 4.22 (CPU
//! backend) computed for real pedestrian frames (`fixtures/detector/`, written
//! by `tools/detector/reference.mjs`) against this port on the same pixels.
//! Needs the published model (`mvassoc models fetch centernet`, or
//! `MVASSOC_CENTERNET` = its model.json) and the frames (`MVASSOC_DETECTOR_FRAMES`:
//! a folder with `vtest_000.png` ... and `basketball1.png`, which
//! `tools/detector/extract_frames.py` writes from Debian's opencv-doc), so it
//! is ignored in plain `cargo test`; `.ci/run` runs it.

use mvassoc_detect::centernet::CenterNet;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn model() -> PathBuf {
    std::env::var_os("MVASSOC_CENTERNET").map(PathBuf::from).expect("MVASSOC_CENTERNET: the path of centernet.json")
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
