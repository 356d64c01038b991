//! Real video: OpenCV's `vtest.avi` (Debian `opencv-doc`; 795 frames of
//! pedestrians, MPEG-4 part 2 / DivX 3 at 10 frames/s) ingested as a
//! one-camera rig, frame by frame against an independent decoder: OpenCV's
//! count, times and pictures, in fixtures/video/vtest_opencv.json
//! (tools/video/opencv_reference.py). Needs FFmpeg and the file: `.ci/run`
//! has both (tools/ensure_ffmpeg.sh, tools/ensure_detector_frames.sh).

use mvassoc_video::{ingest, Ffmpeg, IngestSpec, Sync};
use std::path::{Path, PathBuf};

fn vtest() -> PathBuf {
    let dir = std::env::var("MVASSOC_OPENCV_DATA").unwrap_or_else(|_| "/usr/share/doc/opencv-doc/examples/data".into());
    let p = Path::new(&dir).join("vtest.avi");
    assert!(p.is_file(), "{}: not found (Debian's opencv-doc; or set MVASSOC_OPENCV_DATA)", p.display());
    p
}

/// The fixture's seven numbers of a picture: R, G, B means, grey quadrant means.
fn stats(img: &image::RgbImage) -> [f64; 7] {
    let (w, h) = img.dimensions();
    let mut s = [0.0f64; 7];
    let mut quad = [0.0f64; 4];
    for (x, y, p) in img.enumerate_pixels() {
        let [r, g, b] = p.0.map(f64::from);
        s[0] += r;
        s[1] += g;
        s[2] += b;
        quad[(y >= h / 2) as usize * 2 + (x >= w / 2) as usize] += (r + g + b) / 3.0;
    }
    let n = (w * h) as f64;
    for v in &mut s[..3] {
        *v /= n;
    }
    for (k, q) in quad.iter().enumerate() {
        s[3 + k] = q / (n / 4.0);
    }
    s
}

#[test]
#[ignore = "needs FFmpeg and Debian's opencv-doc (.ci/run has both)"]
fn vtest_avi_ingested_frame_by_frame_as_opencv_decodes_it() {
    let ff = Ffmpeg::locate().unwrap();
    let fixture: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/video/vtest_opencv.json")).unwrap()).unwrap();
    let src = vtest();
    let t = tempfile::tempdir().unwrap();
    let rig = t.path().join("rig.json");
    std::fs::write(
        &rig,
        r#"{"unit": "cm", "cameras": [{"name": "vtest", "image_size": [768, 576], "K": [[700, 0, 384], [0, 700, 288], [0, 0, 1]], "distortion": [0, 0, 0, 0, 0], "rvec": [1.9, 0, 0], "t": [0, 0, 800]}]}"#,
    )
    .unwrap();
    let out = t.path().join("vtest");
    let spec = IngestSpec {
        videos: vec![(1, src.display().to_string())],
        calibration: rig,
        fps: None,
        every: Some(1),
        start: 0.0,
        duration: None,
        sync: Sync::Timestamps,
        out: out.clone(),
        first_id: 0,
        id_step: 1,
    };
    let r = ingest(&ff, &spec, &|_, _| {}).unwrap();
    let want = fixture["frames"].as_array().unwrap();
    assert_eq!(want.len(), 795);
    assert_eq!((r.timeline.count, r.written), (795, 795));
    assert!(r.missing.is_empty(), "{:?}", r.missing);
    let csv = std::fs::read_to_string(out.join("frame_times.csv")).unwrap();
    let times: Vec<f64> = csv.lines().skip(1).map(|l| l.split(',').nth(2).unwrap().parse().unwrap()).collect();
    // The two decoders differ by a level on a few pixels, which adds up
    // along a group of pictures (to about 0.002 of a mean); neighbouring
    // frames differ by 0.019 at least. So each frame must be nearer to
    // OpenCV's same frame than to its neighbours, and within 0.01.
    let want: Vec<Vec<f64>> = want.iter().map(|w| w.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect()).collect();
    let dist = |s: &[f64; 7], w: &[f64]| s.iter().zip(&w[1..]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    let (mut worst, mut closest_other) = (0.0f64, f64::INFINITY);
    for (k, w) in want.iter().enumerate() {
        assert!((times[k] * 1e3 - w[0]).abs() < 1e-3, "frame {k}: at {} s, OpenCV says {} ms", times[k], w[0]);
        let img = image::open(out.join(format!("Image_subsets/C1/{k:08}.png"))).unwrap().to_rgb8();
        let s = stats(&img);
        let d = dist(&s, w);
        let other = [k.wrapping_sub(1), k + 1].iter().filter_map(|&j| want.get(j)).map(|o| dist(&s, o)).fold(f64::INFINITY, f64::min);
        worst = worst.max(d);
        closest_other = closest_other.min(other);
        assert!(d < 0.01 && d < other, "frame {k}: {s:?} is {d:.4} from OpenCV's {:?} and {other:.4} from a neighbour", &w[1..]);
    }
    eprintln!("795 frames: at most {worst:.5} from OpenCV's same frame, at least {closest_other:.4} from a neighbour");
}
