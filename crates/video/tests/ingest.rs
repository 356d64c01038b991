//! Ingest of videos of known content: every frame shows its own number
//! (`mvassoc_video::counter`), so the frames an ingest keeps, their order
//! and their times can be read back from the pixels. Needs FFmpeg
//! (`#[ignore]`d: CI installs it, tools/ensure_ffmpeg.sh).

use mvassoc_video::{counter, encode, ingest, EncodeOptions, Ffmpeg, IngestSpec, Sync};
use std::path::Path;

const W: u32 = 64;
const H: u32 = 48;

/// A 10 frames/s video of `n` frames showing `first`, `first + 1`, ...
fn counter_video(ff: &Ffmpeg, path: &Path, first: u32, n: u32, creation_time: Option<&str>, start_pts: Option<f64>) {
    let frames = (0..n).map(|k| Ok(counter::draw(first + k, W, H)));
    let o = EncodeOptions { fps: 10.0, crf: 18, creation_time: creation_time.map(str::to_string), start_pts, keyframe_every: None };
    assert_eq!(encode(ff, frames, path, &o).unwrap(), n as u64);
}

/// A two-camera rig of 64x48 cameras (the geometry does not matter here).
fn rig(path: &Path) {
    let cam = |name: &str, tx: f64| {
        format!(r#"{{"name": "{name}", "image_size": [{W}, {H}], "K": [[50, 0, 32], [0, 50, 24], [0, 0, 1]], "distortion": [0, 0, 0, 0, 0], "rvec": [0, 0, 0], "t": [{tx}, 0, 500]}}"#)
    };
    std::fs::write(path, format!(r#"{{"unit": "cm", "cameras": [{}, {}]}}"#, cam("C1", 0.0), cam("C2", -100.0))).unwrap();
}

fn spec(dir: &Path, a: &Path, b: &Path, sync: Sync, out: &str) -> IngestSpec {
    IngestSpec {
        videos: vec![(1, a.display().to_string()), (2, b.display().to_string())],
        calibration: dir.join("rig.json"),
        fps: Some(2.0),
        every: None,
        start: 0.0,
        duration: None,
        sync,
        out: dir.join(out),
        first_id: 0,
        id_step: 1,
    }
}

/// Each camera's frames as the counters they show, in frame order.
fn counters(out: &Path, camera: usize) -> Vec<(u32, u32)> {
    let mut v: Vec<(u32, u32)> = std::fs::read_dir(out.join(format!("Image_subsets/C{camera}")))
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            let id: u32 = p.file_stem().unwrap().to_str().unwrap().parse().unwrap();
            (id, counter::read(&image::open(&p).unwrap().to_rgb8()))
        })
        .collect();
    v.sort();
    v
}

#[test]
#[ignore = "needs FFmpeg (tools/ensure_ffmpeg.sh)"]
fn two_cameras_with_a_known_offset_give_every_frame_once_in_order_at_its_time() {
    let ff = Ffmpeg::locate().unwrap();
    let t = tempfile::tempdir().unwrap();
    let dir = t.path();
    rig(&dir.join("rig.json"));
    // One clock of 10 ticks/s: C1 records ticks 0..40, C2 started 0.4 s
    // later (its first frame shows tick 4) and runs to tick 44.
    // Matroska keeps creation_time to the microsecond (MP4 to the second).
    let (a, b) = (dir.join("c1.mkv"), dir.join("c2.mkv"));
    counter_video(&ff, &a, 0, 40, Some("2026-12-18T12:00:00.000000Z"), None);
    counter_video(&ff, &b, 4, 40, Some("2026-12-18T12:00:00.400000Z"), None);
    // A recorder that stamps one clock into the timestamps: C2's first at 0.4 s.
    let (pa, pb) = (dir.join("p1.mkv"), dir.join("p2.mkv"));
    counter_video(&ff, &pa, 0, 40, None, None);
    counter_video(&ff, &pb, 4, 40, None, Some(0.4));
    let want: Vec<(u32, u32)> = (0..8).map(|k| (k, 4 + 5 * k)).collect();
    // By the offset, by the recordings' creation times, by their
    // presentation times: the same frames.
    for (sync, out, a, b) in [
        (Sync::Offsets(vec![(2, -0.4)]), "by-offset", &a, &b),
        (Sync::Timestamps, "by-time", &a, &b),
        (Sync::Timestamps, "by-pts", &pa, &pb),
    ] {
        let r = ingest(&ff, &spec(dir, a, b, sync, out), &|_, _| {}).unwrap();
        assert_eq!((r.timeline.count, r.written, r.kept), (8, 16, 0), "{out}");
        assert!(r.missing.is_empty());
        assert!((r.timeline.start_s - 0.4).abs() < 1e-6, "{out}: {}", r.timeline.start_s);
        let out = dir.join(out);
        assert_eq!(counters(&out, 1), want);
        assert_eq!(counters(&out, 2), want);
        // The times file: tick k at rig time 0.4 + k/2, C1 at that pts, C2 0.4 s earlier in its own.
        let csv = std::fs::read_to_string(out.join("frame_times.csv")).unwrap();
        let rows: Vec<Vec<f64>> = csv.lines().skip(1).map(|l| l.split(',').map(|x| x.parse().unwrap()).collect()).collect();
        assert_eq!(rows.len(), 8);
        for (k, r) in rows.iter().enumerate() {
            let t = 0.4 + k as f64 * 0.5;
            // By pts, C2's clock is C1's: the same pts.
            let c2 = if out.ends_with("by-pts") { t } else { t - 0.4 };
            assert!((r[1] - t).abs() < 1e-6 && (r[2] - t).abs() < 1e-6 && (r[3] - c2).abs() < 1e-6, "{r:?}");
        }
        // The folder opens as a dataset without annotations: 8 frames.
        let ds = mvassoc_datasets::Dataset::open(&out, None).unwrap();
        assert_eq!((ds.frames.len(), ds.has_annotations), (8, false));
        assert!(ds.annotations(ds.frames[0]).unwrap().persons.is_empty());
    }
    // Resume: two frames lost, a second run writes just those.
    let out = dir.join("by-offset");
    std::fs::remove_file(out.join("Image_subsets/C2/00000003.png")).unwrap();
    std::fs::remove_file(out.join("Image_subsets/C1/00000007.png")).unwrap();
    let r = ingest(&ff, &spec(dir, &a, &b, Sync::Offsets(vec![(2, -0.4)]), "by-offset"), &|_, _| {}).unwrap();
    assert_eq!((r.written, r.kept), (2, 14));
    assert_eq!(counters(&out, 2), want);
    // Other settings into the same folder: refused, nothing touched.
    let mut other = spec(dir, &a, &b, Sync::Offsets(vec![(2, -0.3)]), "by-offset");
    let e = format!("{:#}", ingest(&ff, &other, &|_, _| {}).unwrap_err());
    assert!(e.contains("ingested with other settings"), "{e}");
    // --start and --duration: ticks from rig time 1.4 for 1.5 s.
    other = spec(dir, &a, &b, Sync::Offsets(vec![(2, -0.4)]), "window");
    other.start = 1.0;
    other.duration = Some(1.5);
    let r = ingest(&ff, &other, &|_, _| {}).unwrap();
    assert_eq!(r.timeline.count, 3);
    assert_eq!(counters(&dir.join("window"), 2), vec![(0, 14), (1, 19), (2, 24)]);
    // Nothing temporary left anywhere.
    for e in walk(dir) {
        assert!(!e.to_string_lossy().contains(".partial"), "{}", e.display());
    }
}

fn walk(d: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(d).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        }
        out.push(p);
    }
    out
}

#[test]
#[ignore = "needs FFmpeg (tools/ensure_ffmpeg.sh)"]
fn bad_input_gives_one_line_naming_the_source() {
    let ff = Ffmpeg::locate().unwrap();
    let t = tempfile::tempdir().unwrap();
    let dir = t.path();
    rig(&dir.join("rig.json"));
    let a = dir.join("c1.mp4");
    counter_video(&ff, &a, 0, 10, None, None);
    let corrupt = dir.join("corrupt.mp4");
    std::fs::write(&corrupt, b"this is not a video at all").unwrap();
    let missing = dir.join("nope.mp4");
    let run = |s: IngestSpec| format!("{:#}", ingest(&ff, &s, &|_, _| {}).unwrap_err());
    let e = run(spec(dir, &a, &missing, Sync::Timestamps, "o1"));
    assert_eq!(e, format!("{}: video file not found", missing.display()));
    let e = run(spec(dir, &a, &corrupt, Sync::Timestamps, "o2"));
    assert!(e.starts_with(&format!("{}: not a readable video", corrupt.display())) && !e.contains('\n'), "{e}");
    let mut twice = spec(dir, &a, &a, Sync::Timestamps, "o3");
    twice.videos[1].0 = 1;
    assert_eq!(run(twice), "--video C1 is given twice");
    // A camera of the calibration without a video.
    let mut one = spec(dir, &a, &a, Sync::Timestamps, "o4");
    one.videos.pop();
    assert_eq!(run(one), "the calibration has 2 cameras; --video gives none for C2");
    // A video whose size is not the calibration's.
    let big = dir.join("big.mp4");
    encode(&ff, (0..3).map(|k| Ok(counter::draw(k, 2 * W, H))), &big, &EncodeOptions::default()).unwrap();
    let e = run(spec(dir, &a, &big, Sync::Timestamps, "o5"));
    assert_eq!(e, format!("{}: the video is 128x48 but the calibration of C2 is for 64x48", big.display()));
}
