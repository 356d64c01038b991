//! Where FFmpeg is, and what a video holds (`ffprobe`).

use anyhow::{bail, Context, Result};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The FFmpeg binaries mvassoc drives.
#[derive(Clone, Debug)]
pub struct Ffmpeg {
    /// `ffmpeg`: decodes and encodes.
    pub ffmpeg: PathBuf,
    /// `ffprobe`: reads a source's streams without decoding them.
    pub ffprobe: PathBuf,
}

impl Ffmpeg {
    /// `MVASSOC_FFMPEG` (the `ffmpeg` binary; `ffprobe` beside it) or the
    /// `PATH`'s; a one-line error saying how to get them when absent.
    pub fn locate() -> Result<Self> {
        let (ffmpeg, ffprobe) = match std::env::var_os("MVASSOC_FFMPEG") {
            Some(p) => {
                let ffmpeg = PathBuf::from(p);
                let probe = ffmpeg.with_file_name(ffmpeg.file_name().map_or("ffprobe".into(), |n| n.to_string_lossy().replace("ffmpeg", "ffprobe")));
                (ffmpeg, probe)
            }
            None => (PathBuf::from("ffmpeg"), PathBuf::from("ffprobe")),
        };
        let this = Self { ffmpeg, ffprobe };
        for bin in [&this.ffmpeg, &this.ffprobe] {
            let ok = Command::new(bin).arg("-version").output().map(|o| o.status.success()).unwrap_or(false);
            if !ok {
                bail!(
                    "{}: FFmpeg not found or not runnable (video needs it: install Debian's `ffmpeg`, or set MVASSOC_FFMPEG to an ffmpeg binary with ffprobe beside it)",
                    bin.display()
                );
            }
        }
        Ok(this)
    }

    /// The first line of `ffmpeg -version` (for the records of what decoded).
    pub fn version(&self) -> String {
        Command::new(&self.ffmpeg)
            .arg("-version")
            .output()
            .ok()
            .and_then(|o| String::from_utf8_lossy(&o.stdout).lines().next().map(str::to_string))
            .unwrap_or_default()
    }
}

/// What `ffprobe` says of a source's first video stream.
#[derive(Clone, Debug, PartialEq)]
pub struct Probe {
    /// The codec (`h264`, `mpeg4`, ...).
    pub codec: String,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// The stream's frame rate (its average; the nominal one when unknown).
    pub fps: f64,
    /// The presentation time of the stream's first frame, seconds (0 for most
    /// files; a live stream's or a transport stream's clock otherwise).
    pub start_time: f64,
    /// The stream's duration in seconds, when the container says it.
    pub duration: Option<f64>,
    /// The number of frames, when the container says it.
    pub frames: Option<u64>,
    /// The recording's `creation_time` tag (ISO 8601), stream's or file's.
    pub creation_time: Option<String>,
}

#[derive(Deserialize)]
struct ProbeJson {
    #[serde(default)]
    streams: Vec<StreamJson>,
    format: Option<FormatJson>,
}

#[derive(Deserialize)]
struct StreamJson {
    codec_name: Option<String>,
    width: Option<u32>,
    height: Option<u32>,
    avg_frame_rate: Option<String>,
    r_frame_rate: Option<String>,
    start_time: Option<String>,
    duration: Option<String>,
    nb_frames: Option<String>,
    #[serde(default)]
    tags: std::collections::HashMap<String, String>,
}

#[derive(Deserialize)]
struct FormatJson {
    duration: Option<String>,
    #[serde(default)]
    tags: std::collections::HashMap<String, String>,
}

/// `25/1` or `30000/1001` as a number; `None` for `0/0` and the like.
fn rate(s: &str) -> Option<f64> {
    let (a, b) = s.split_once('/').unwrap_or((s, "1"));
    let (a, b) = (a.trim().parse::<f64>().ok()?, b.trim().parse::<f64>().ok()?);
    (a > 0.0 && b > 0.0).then(|| a / b)
}

/// Reads a source's first video stream. `source` is a file or a URL
/// (`rtsp://`, `http://`, ...); the error names it in one line.
pub fn probe(ff: &Ffmpeg, source: &str) -> Result<Probe> {
    if !source.contains("://") && !Path::new(source).is_file() {
        bail!("{source}: video file not found");
    }
    let out = Command::new(&ff.ffprobe)
        .args(["-v", "error", "-select_streams", "v:0", "-show_streams", "-show_format", "-of", "json", "-rw_timeout", "10000000"])
        .arg(source)
        .output()
        .with_context(|| format!("{source}: cannot run {}", ff.ffprobe.display()))?;
    if !out.status.success() {
        let why = String::from_utf8_lossy(&out.stderr);
        let why = why.lines().map(str::trim).rfind(|l| !l.is_empty()).unwrap_or("ffprobe failed").to_string();
        bail!("{source}: not a readable video ({why})");
    }
    parse_probe(source, &out.stdout)
}

fn parse_probe(source: &str, json: &[u8]) -> Result<Probe> {
    let p: ProbeJson = serde_json::from_slice(json).with_context(|| format!("{source}: ffprobe's answer is not JSON"))?;
    let Some(s) = p.streams.into_iter().next() else { bail!("{source}: no video stream") };
    let (Some(width), Some(height)) = (s.width, s.height) else { bail!("{source}: the video stream has no frame size") };
    let fps = s
        .avg_frame_rate
        .as_deref()
        .and_then(rate)
        .or_else(|| s.r_frame_rate.as_deref().and_then(rate))
        .with_context(|| format!("{source}: the video stream has no frame rate"))?;
    let num = |v: &Option<String>| v.as_deref().and_then(|x| x.parse::<f64>().ok()).filter(|x| x.is_finite());
    let format = p.format.as_ref();
    let creation_time = s.tags.get("creation_time").or_else(|| format.and_then(|f| f.tags.get("creation_time"))).cloned();
    Ok(Probe {
        codec: s.codec_name.unwrap_or_default(),
        width,
        height,
        fps,
        start_time: num(&s.start_time).unwrap_or(0.0),
        duration: num(&s.duration).or_else(|| format.and_then(|f| num(&f.duration))),
        frames: s.nb_frames.as_deref().and_then(|x| x.parse().ok()),
        creation_time,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_ffprobes_json() {
        let j = br#"{"streams":[{"codec_name":"h264","width":1920,"height":1080,"avg_frame_rate":"30000/1001",
            "r_frame_rate":"30000/1001","start_time":"1.400000","duration":"10.0","nb_frames":"300",
            "tags":{"creation_time":"2026-12-18T12:00:00.400000Z"}}],"format":{"duration":"10.5"}}"#;
        let p = parse_probe("a.mp4", j).unwrap();
        assert_eq!((p.width, p.height, p.frames), (1920, 1080, Some(300)));
        assert!((p.fps - 29.97).abs() < 0.01);
        assert_eq!(p.start_time, 1.4);
        assert_eq!(p.duration, Some(10.0));
        assert_eq!(p.creation_time.as_deref(), Some("2026-12-18T12:00:00.400000Z"));
        // No average rate (a live stream): the nominal one.
        let j = br#"{"streams":[{"codec_name":"mpeg4","width":768,"height":576,"avg_frame_rate":"0/0","r_frame_rate":"10/1"}]}"#;
        let p = parse_probe("v.avi", j).unwrap();
        assert_eq!((p.fps, p.start_time, p.duration), (10.0, 0.0, None));
        let e = parse_probe("x.mp4", br#"{"streams":[]}"#).unwrap_err().to_string();
        assert_eq!(e, "x.mp4: no video stream");
    }
}
