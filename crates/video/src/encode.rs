//! Encoding frames into a video (H.264 in MP4 through FFmpeg's libx264):
//! `mvassoc synth --video` and the tests' videos of known content.

use crate::ffmpeg::Ffmpeg;
use anyhow::{bail, Context, Result};
use ffmpeg_sidecar::command::FfmpegCommand;
use image::RgbImage;
use std::io::Write;
use std::path::Path;

/// How a video is written.
#[derive(Clone, Debug)]
pub struct EncodeOptions {
    /// Frames per second of the video.
    pub fps: f64,
    /// libx264's constant rate factor (0 lossless, 18 visually lossless, 23 its default).
    pub crf: u32,
    /// The recording's `creation_time` (ISO 8601, e.g. `2026-12-18T12:00:00.400000Z`):
    /// the clock `ingest --sync timestamps` aligns cameras by. MP4 keeps it
    /// to the second, Matroska (`.mkv`) to the microsecond.
    pub creation_time: Option<String>,
    /// The first frame's presentation time in seconds (a recorder that
    /// stamps a shared clock into the timestamps); 0 when `None`.
    pub start_pts: Option<f64>,
    /// A key frame at least every this many frames (a live stream's
    /// viewers start at one); libx264's default (250) when `None`.
    pub keyframe_every: Option<u32>,
}

impl Default for EncodeOptions {
    fn default() -> Self {
        Self { fps: 2.0, crf: 18, creation_time: None, start_pts: None, keyframe_every: None }
    }
}

/// Writes `frames` (all of one size) to `out` (`.mp4`), through a temporary
/// file beside it, so that a failed encode leaves no half-written video.
pub fn encode(ff: &Ffmpeg, frames: impl IntoIterator<Item = Result<RgbImage>>, out: &Path, o: &EncodeOptions) -> Result<u64> {
    let mut frames = frames.into_iter().peekable();
    let (w, h) = match frames.peek() {
        Some(Ok(f)) => f.dimensions(),
        Some(Err(_)) => return Err(frames.next().and_then(Result::err).unwrap_or_else(|| anyhow::anyhow!("no frame"))),
        None => bail!("{}: no frames to encode", out.display()),
    };
    anyhow::ensure!(w % 2 == 0 && h % 2 == 0, "{}: H.264 in 4:2:0 needs even sides, not {w}x{h}", out.display());
    let tmp = out.with_file_name(format!(".{}.partial", out.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned())));
    let mut cmd = FfmpegCommand::new_with_path(&ff.ffmpeg);
    cmd.hide_banner()
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-s", &format!("{w}x{h}"), "-framerate", &format!("{}", o.fps), "-i", "-"])
        .args(["-c:v", "libx264", "-preset", "veryfast", "-crf", &o.crf.to_string(), "-pix_fmt", "yuv420p"]);
    if let Some(t) = &o.creation_time {
        cmd.args(["-metadata", &format!("creation_time={t}")]);
    }
    if let Some(g) = o.keyframe_every {
        cmd.args(["-g", &g.max(1).to_string()]);
    }
    if let Some(t) = o.start_pts {
        cmd.args(["-output_ts_offset", &format!("{t:.6}")]);
    }
    // The container from the final name (the temporary one ends `.partial`).
    let format = match out.extension().and_then(|e| e.to_str()) {
        Some("mkv") => "matroska",
        Some("ts") => "mpegts",
        _ => "mp4",
    };
    cmd.args(["-f", format]).overwrite().output(&tmp);
    let mut child = cmd.spawn().with_context(|| format!("{}: cannot start {}", out.display(), ff.ffmpeg.display()))?;
    let mut stdin = child.take_stdin().context("ffmpeg has no stdin")?;
    // The log must be read while frames go in, or FFmpeg blocks on it.
    let log = child.take_stderr().map(|mut e| {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = std::io::Read::read_to_string(&mut e, &mut s);
            s
        })
    });
    let mut n = 0u64;
    let mut failure = None;
    for f in frames {
        let f = match f {
            Ok(f) => f,
            Err(e) => {
                failure = Some(e);
                break;
            }
        };
        if f.dimensions() != (w, h) {
            failure = Some(anyhow::anyhow!("{}: frame {n} is {}x{}, the first was {w}x{h}", out.display(), f.width(), f.height()));
            break;
        }
        if let Err(e) = stdin.write_all(f.as_raw()) {
            failure = Some(anyhow::anyhow!("{}: FFmpeg stopped taking frames: {e}", out.display()));
            break;
        }
        n += 1;
    }
    drop(stdin);
    let status = child.wait()?;
    let log = log.and_then(|h| h.join().ok()).unwrap_or_default();
    if let Some(e) = failure {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    if !status.success() {
        let _ = std::fs::remove_file(&tmp);
        let why = log.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("FFmpeg failed").trim().to_string();
        bail!("{}: encoding failed: {why}", out.display());
    }
    std::fs::rename(&tmp, out).with_context(|| format!("{}: cannot write", out.display()))?;
    Ok(n)
}
