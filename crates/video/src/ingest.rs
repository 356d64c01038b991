//! `mvassoc ingest`: a rig's recordings made into the WILDTRACK layout the
//! rest of mvassoc reads: `Image_subsets/C<n>/<frame>.png` at one rate for
//! every camera, the calibration copied in, and beside them
//! `alignment.json` (how the cameras were put on one clock) and
//! `frame_times.csv` (each frame's rig time and each camera's source time).
//!
//! Every image is written to a temporary name and renamed, so a dataset
//! never holds a half-written frame; a second run with the same settings
//! writes only the frames that are missing (an interrupted ingest resumes).

use crate::decode::{decode, DecodeOptions};
use crate::ffmpeg::{probe, Ffmpeg, Probe};
use crate::sync::{timeline, Sync, Timeline};
use anyhow::{bail, Context, Result};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::ImageEncoder;
use mvassoc_datasets::{Dataset, CAMERAS_JSON_FILE, SYNTH_METADATA_FILE};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// What to ingest.
#[derive(Clone, Debug)]
pub struct IngestSpec {
    /// Per camera (1-based) its recording (a file or URL).
    pub videos: Vec<(usize, String)>,
    /// A `cameras.json`, a `calibrations` folder in WILDTRACK's layout, or a
    /// dataset folder holding one.
    pub calibration: PathBuf,
    /// Output frames per second (`None` with `every`: a rate from the first camera).
    pub fps: Option<f64>,
    /// Every N-th frame of the first camera instead of `fps`.
    pub every: Option<u32>,
    /// Seconds to skip from the first common time.
    pub start: f64,
    /// Seconds to ingest (to the earliest end when `None`).
    pub duration: Option<f64>,
    /// How the cameras' clocks are aligned.
    pub sync: Sync,
    /// The dataset folder to write.
    pub out: PathBuf,
    /// Frame number of tick k: `first_id + k * id_step`.
    pub first_id: u32,
    /// See `first_id` (WILDTRACK numbers its 2 frames/s by 5).
    pub id_step: u32,
}

/// What an ingest did.
#[derive(Clone, Debug, Serialize)]
pub struct IngestReport {
    /// The cameras on one clock, and the ticks.
    pub timeline: Timeline,
    /// Images written by this run.
    pub written: u64,
    /// Images that were there already (a resumed ingest).
    pub kept: u64,
    /// (camera, frame) with no source frame near its time (a gap in a recording).
    pub missing: Vec<(usize, u32)>,
}

/// What `alignment.json` holds: the settings (a resumed ingest must have
/// the same) and the timeline.
#[derive(Serialize)]
struct Alignment<'a> {
    schema: &'static str,
    settings: Settings<'a>,
    timeline: &'a Timeline,
    decoder: String,
}

#[derive(Serialize, PartialEq)]
struct Settings<'a> {
    videos: &'a [(usize, String)],
    fps: f64,
    start: f64,
    duration: Option<f64>,
    sync: String,
    first_id: u32,
    id_step: u32,
}

/// Writes `bytes` to `path` through a temporary file beside it.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(mvassoc_datasets::io::write_atomic(path, bytes)?)
}

/// Copies the calibration into `out` and returns the rig it describes.
fn copy_calibration(src: &Path, out: &Path) -> Result<Dataset> {
    fn copy_dir(from: &Path, to: &Path) -> Result<()> {
        std::fs::create_dir_all(to).with_context(|| format!("{}: cannot create", to.display()))?;
        for e in std::fs::read_dir(from).with_context(|| format!("{}: cannot read", from.display()))? {
            let e = e?;
            let p = e.path();
            if p.is_dir() {
                copy_dir(&p, &to.join(e.file_name()))?;
            } else {
                let bytes = std::fs::read(&p).with_context(|| format!("{}: cannot read", p.display()))?;
                write_atomic(&to.join(e.file_name()), &bytes)?;
            }
        }
        Ok(())
    }
    if src.is_file() {
        let bytes = std::fs::read(src).with_context(|| format!("{}: cannot read", src.display()))?;
        write_atomic(&out.join(CAMERAS_JSON_FILE), &bytes)?;
    } else if src.join("calibrations").is_dir() {
        copy_dir(&src.join("calibrations"), &out.join("calibrations"))?;
        // A rendered dataset's size lives beside its calibration.
        if src.join(SYNTH_METADATA_FILE).is_file() {
            let bytes = std::fs::read(src.join(SYNTH_METADATA_FILE))?;
            write_atomic(&out.join(SYNTH_METADATA_FILE), &bytes)?;
        }
    } else if src.join("extrinsic").is_dir() {
        copy_dir(src, &out.join("calibrations"))?;
    } else if src.is_dir() {
        bail!("{}: --calibration holds neither calibrations/ nor extrinsic/ (nor is it a cameras.json)", src.display());
    } else {
        bail!("{}: --calibration not found", src.display());
    }
    let (description, cameras) = Dataset::open_calibration(out, None, None).with_context(|| format!("--calibration {}", src.display()))?;
    Ok(Dataset { root: out.to_path_buf(), description, cameras, frames: Vec::new(), has_images: true, has_annotations: false })
}

/// A frame's PNG, fast to write (ingest is bound by it at 1080p; a camera
/// with `--images` writes one per frame).
pub fn png(img: &image::RgbImage) -> Result<Vec<u8>> {
    let mut buf = Vec::with_capacity(img.as_raw().len() / 2);
    PngEncoder::new_with_quality(&mut buf, CompressionType::Fast, FilterType::Adaptive)
        .write_image(img.as_raw(), img.width(), img.height(), image::ExtendedColorType::Rgb8)?;
    Ok(buf)
}

/// Ingests the recordings; `progress` is called once per image done.
pub fn ingest(ff: &Ffmpeg, spec: &IngestSpec, progress: &(dyn Fn(u64, u64) + std::marker::Sync)) -> Result<IngestReport> {
    if spec.videos.is_empty() {
        bail!("no --video given (C1=FILE ...)");
    }
    for (i, (c, _)) in spec.videos.iter().enumerate() {
        if spec.videos[..i].iter().any(|(d, _)| d == c) {
            bail!("--video C{c} is given twice");
        }
    }
    anyhow::ensure!(spec.id_step >= 1, "--id-step must be 1 or more");
    let probes: Vec<(usize, String, Probe)> =
        spec.videos.iter().map(|(c, s)| Ok((*c, s.clone(), probe(ff, s)?))).collect::<Result<_>>()?;
    std::fs::create_dir_all(&spec.out).with_context(|| format!("{}: cannot create the dataset folder", spec.out.display()))?;
    let rig = copy_calibration(&spec.calibration, &spec.out)?;
    for (c, src, p) in &probes {
        let Some(cam) = rig.cameras.get(c - 1) else {
            bail!("--video C{c}: the calibration has cameras C1..C{}", rig.cameras.len());
        };
        if (p.width, p.height) != (cam.size.width, cam.size.height) {
            bail!("{src}: the video is {}x{} but the calibration of C{c} is for {}", p.width, p.height, cam.size);
        }
    }
    if rig.cameras.len() != probes.len() {
        let missing: Vec<String> = (1..=rig.cameras.len()).filter(|c| !probes.iter().any(|p| p.0 == *c)).map(|c| format!("C{c}")).collect();
        bail!("the calibration has {} cameras; --video gives none for {}", rig.cameras.len(), missing.join(","));
    }
    let tl = timeline(&probes, &spec.sync, spec.fps, spec.every, spec.start, spec.duration)?;
    let settings = Settings {
        videos: &spec.videos,
        fps: tl.fps,
        start: spec.start,
        duration: spec.duration,
        sync: format!("{:?}", spec.sync),
        first_id: spec.first_id,
        id_step: spec.id_step,
    };
    let align_path = spec.out.join("alignment.json");
    if align_path.is_file() {
        // Resuming: only with the same settings (else frames would mix).
        let old: serde_json::Value = serde_json::from_slice(&std::fs::read(&align_path)?).with_context(|| format!("{}: malformed JSON", align_path.display()))?;
        if old.get("settings") != Some(&serde_json::to_value(&settings)?) {
            bail!("{}: this folder was ingested with other settings; use a new --out (or delete it)", spec.out.display());
        }
    }
    let last = spec.first_id as u64 + (tl.count - 1) * spec.id_step as u64;
    anyhow::ensure!(last <= u32::MAX as u64, "{} frames from --first-id {} by --id-step {} pass frame number 2^32", tl.count, spec.first_id, spec.id_step);
    let alignment = Alignment { schema: "mvassoc.alignment/1", settings, timeline: &tl, decoder: ff.version() };
    write_atomic(&align_path, &serde_json::to_vec_pretty(&alignment)?)?;

    let id = |k: u64| spec.first_id + (k as u32) * spec.id_step;
    let total = tl.count * tl.cameras.len() as u64;
    let done = AtomicU64::new(0);
    let written = AtomicU64::new(0);
    // Per camera: each tick's source time (None: no frame near it).
    let results: Vec<Result<Vec<Option<f64>>>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..tl.cameras.len())
            .map(|k| {
                let (tl, done, written) = (&tl, &done, &written);
                s.spawn(move || -> Result<Vec<Option<f64>>> {
                    let cam = &tl.cameras[k];
                    let dir = spec.out.join("Image_subsets").join(format!("C{}", cam.camera));
                    std::fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
                    let ticks = tl.ticks(k);
                    // Seek near the first tick (two seconds before, for the key frame).
                    let seek = (ticks.first - cam.start_pts - 2.0).max(0.0);
                    let mut times = vec![None; tl.count as usize];
                    for f in decode(ff, &cam.source, ticks, &DecodeOptions { seek: Some(seek), ..Default::default() })? {
                        let f = f?;
                        if f.tick >= tl.count {
                            break;
                        }
                        times[f.tick as usize] = Some(f.pts);
                        let path = dir.join(format!("{:08}.png", id(f.tick)));
                        if !path.is_file() {
                            write_atomic(&path, &png(&f.image)?)?;
                            written.fetch_add(1, Ordering::Relaxed);
                        }
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                    }
                    Ok(times)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("a decoding thread panicked")))).collect()
    });
    let times = results.into_iter().collect::<Result<Vec<_>>>()?;
    let mut csv = String::from("frame,time_s");
    for c in &tl.cameras {
        csv += &format!(",C{}_pts_s", c.camera);
    }
    csv.push('\n');
    let mut missing = Vec::new();
    for k in 0..tl.count {
        csv += &format!("{},{:.6}", id(k), tl.time(k));
        for (ci, t) in times.iter().enumerate() {
            match t[k as usize] {
                Some(p) => csv += &format!(",{p:.6}"),
                None => {
                    csv.push(',');
                    missing.push((tl.cameras[ci].camera, id(k)));
                }
            }
        }
        csv.push('\n');
    }
    write_atomic(&spec.out.join("frame_times.csv"), csv.as_bytes())?;
    let written = written.load(Ordering::Relaxed);
    let present = times.iter().map(|t| t.iter().filter(|x| x.is_some()).count() as u64).sum::<u64>();
    Ok(IngestReport { timeline: tl, written, kept: present - written, missing })
}
