//! Decoding a source at a rig's frame rate: FFmpeg picks, for every tick of
//! the rig's clock, the source frame nearest to it, and says that frame's
//! presentation time; frames between ticks are never converted to RGB.

use crate::ffmpeg::Ffmpeg;
use anyhow::{bail, Result};
use ffmpeg_sidecar::command::FfmpegCommand;
use ffmpeg_sidecar::event::{FfmpegEvent, LogLevel};
use image::RgbImage;
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError};
use std::time::Duration;

/// Which source frames a decode keeps: tick `k` wants the frame whose
/// presentation time is nearest to `first + k * interval` (the first frame
/// at or after `first + k * interval - half`, `half` being half the
/// source's frame interval).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ticks {
    /// The presentation time (seconds, the source's own clock) tick 0 wants.
    pub first: f64,
    /// Seconds between ticks (1 / the rig's frame rate).
    pub interval: f64,
    /// Half the source's frame interval.
    pub half: f64,
    /// Ticks wanted (`None`: to the end of the source).
    pub count: Option<u64>,
}

/// Slack on every comparison of times (seconds): a frame exactly half a
/// source interval from a tick stays on the same side in FFmpeg and here.
const EPS: f64 = 1e-6;

impl Ticks {
    /// The tick a frame at presentation time `t` serves (it may be past
    /// ticks that had no frame: a gap in the source).
    pub fn tick_of(&self, t: f64) -> i64 {
        ((t - self.first + self.half + EPS) / self.interval).floor() as i64
    }

    /// FFmpeg's `select` expression for these ticks: a frame passes when it
    /// is the first at or after the next tick's window, and the next tick is
    /// then the one after the tick it serves (`ld(0)`/`st(0)`: the filter's
    /// own variable, so the choice costs FFmpeg one comparison per frame).
    pub fn select_expr(&self) -> String {
        let (o, dt, h) = (self.first, self.interval, self.half);
        // Inside a filtergraph, commas between a function's arguments are escaped.
        let h = h + EPS;
        format!("select='if(gte(t\\,{o:.9}+ld(0)*{dt:.9}-{h:.9})\\,st(0\\,floor((t-{o:.9}+{h:.9})/{dt:.9})+1)\\,0)'")
    }
}

/// One decoded frame.
#[derive(Clone, Debug)]
pub struct Frame {
    /// The tick it serves (0-based).
    pub tick: u64,
    /// Its presentation time in the source, seconds.
    pub pts: f64,
    /// Its pixels.
    pub image: RgbImage,
}

/// How a decode reads its source.
#[derive(Clone, Debug, Default)]
pub struct DecodeOptions {
    /// Read at the source's own rate (`-re`): a file played as a camera would
    /// deliver it. Live sources come at their rate anyway.
    pub realtime: bool,
    /// Start reading here (seconds of the source's clock; FFmpeg seeks to the
    /// key frame before it and drops what precedes it exactly).
    pub seek: Option<f64>,
    /// Give up when no frame came for this long (a stalled stream); the
    /// first frame may take [`FIRST_FRAME_SLACK`] longer (FFmpeg reads a
    /// stream's first second to learn its format).
    pub stall: Option<Duration>,
    /// Times from the source's first frame (0) instead of its own clock: a
    /// live stream, whose clock is unknown before it plays.
    pub from_zero: bool,
    /// RTSP over `tcp` (interleaved: through NAT and firewalls, no loss)
    /// or `udp`; `None`: TCP.
    pub rtsp_transport: Option<String>,
}

/// How much longer than `stall` a source's first frame may take.
pub const FIRST_FRAME_SLACK: Duration = Duration::from_secs(5);

enum Item {
    Frame(ffmpeg_sidecar::event::OutputVideoFrame),
    Pts(f64),
    Error(String),
}

/// A running decode: an iterator over the wanted frames, in order. Dropping
/// it stops FFmpeg.
pub struct Decoder {
    source: String,
    ticks: Ticks,
    child: ffmpeg_sidecar::child::FfmpegChild,
    rx: Receiver<Item>,
    frames: std::collections::VecDeque<ffmpeg_sidecar::event::OutputVideoFrame>,
    pts: std::collections::VecDeque<f64>,
    stall: Option<Duration>,
    errors: Vec<String>,
    done: bool,
    delivered: u64,
}

/// Starts decoding `source` (a file or URL) at `ticks`.
pub fn decode(ff: &Ffmpeg, source: &str, ticks: Ticks, opts: &DecodeOptions) -> Result<Decoder> {
    if !(ticks.interval > 0.0 && ticks.interval.is_finite() && ticks.half >= 0.0 && ticks.first.is_finite()) {
        bail!("{source}: bad frame selection {ticks:?}");
    }
    let mut cmd = FfmpegCommand::new_with_path(&ff.ffmpeg);
    cmd.hide_banner();
    if opts.realtime {
        cmd.arg("-re");
    }
    // The source's own timestamps all the way through: `t` in the select
    // expression and showinfo's pts_time are its presentation times.
    if !opts.from_zero {
        cmd.arg("-copyts");
    }
    if let Some(s) = opts.seek.filter(|s| *s > 0.0) {
        cmd.args(["-ss", &format!("{s:.6}")]);
    }
    if source.starts_with("rtsp://") || source.starts_with("rtsps://") {
        cmd.args(["-rtsp_transport", opts.rtsp_transport.as_deref().unwrap_or("tcp")]);
    }
    if opts.from_zero {
        // A live stream's format from its first second (FFmpeg's default is 5).
        cmd.args(["-analyzeduration", "1000000"]);
    }
    cmd.input(source);
    cmd.args(["-an", "-sn", "-dn"]);
    cmd.filter(format!("{},showinfo", ticks.select_expr()));
    if let Some(n) = ticks.count {
        cmd.args(["-frames:v", &n.to_string()]);
    }
    // Every selected frame once, at its own time (no duplicates, no drops).
    cmd.args(["-fps_mode", "passthrough"]);
    cmd.rawvideo();
    let mut child = cmd.spawn().map_err(|e| anyhow::anyhow!("{source}: cannot start {}: {e}", ff.ffmpeg.display()))?;
    let iter = child.iter().map_err(|e| anyhow::anyhow!("{source}: {e}"))?;
    // The iterator blocks; a thread of its own lets the reader time out on a
    // stalled stream. Frames and their showinfo lines come on two pipes, in
    // the same order each.
    let (tx, rx) = sync_channel(4);
    std::thread::spawn(move || {
        for ev in iter {
            let item = match ev {
                FfmpegEvent::OutputFrame(f) => Item::Frame(f),
                FfmpegEvent::Log(level, line) => {
                    if let Some(t) = showinfo_pts(&line) {
                        Item::Pts(t)
                    } else if matches!(level, LogLevel::Error | LogLevel::Fatal) {
                        Item::Error(line.trim_start_matches("[error]").trim_start_matches("[fatal]").trim().to_string())
                    } else {
                        continue;
                    }
                }
                FfmpegEvent::Error(e) if !e.contains("No streams found") => Item::Error(e),
                _ => continue,
            };
            if tx.send(item).is_err() {
                break;
            }
        }
    });
    Ok(Decoder {
        source: source.to_string(),
        ticks,
        child,
        rx,
        frames: Default::default(),
        pts: Default::default(),
        stall: opts.stall,
        errors: Vec::new(),
        done: false,
        delivered: 0,
    })
}

/// The `pts_time` of a showinfo line (`[Parsed_showinfo_1 @ 0x..] n: 3 pts: 1536 pts_time:0.12 ...`).
fn showinfo_pts(line: &str) -> Option<f64> {
    if !line.contains("showinfo") {
        return None;
    }
    let rest = &line[line.find(" pts_time:")? + " pts_time:".len()..];
    rest.split_whitespace().next()?.parse().ok()
}

impl Decoder {
    /// The source it reads.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// Stops FFmpeg (also done on drop).
    pub fn stop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    fn pair(&mut self) -> Option<Result<Frame>> {
        if self.frames.is_empty() || self.pts.is_empty() {
            return None;
        }
        let f = self.frames.pop_front()?;
        let pts = self.pts.pop_front()?;
        let Some(image) = RgbImage::from_raw(f.width, f.height, f.data) else {
            return Some(Err(anyhow::anyhow!("{}: a frame of {}x{} came with the wrong number of bytes", self.source, f.width, f.height)));
        };
        let tick = self.ticks.tick_of(pts).max(0) as u64;
        Some(Ok(Frame { tick, pts, image }))
    }
}

impl Iterator for Decoder {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Result<Frame>> {
        loop {
            if let Some(f) = self.pair() {
                self.delivered += 1;
                return Some(f);
            }
            if self.done {
                return None;
            }
            let wait = self.stall.map(|d| if self.delivered == 0 { d + FIRST_FRAME_SLACK } else { d });
            let item = match wait {
                Some(d) => match self.rx.recv_timeout(d) {
                    Ok(i) => Some(i),
                    Err(RecvTimeoutError::Timeout) => {
                        self.done = true;
                        self.stop();
                        return Some(Err(anyhow::anyhow!("{}: no frame for {:.1} s (stalled)", self.source, d.as_secs_f64())));
                    }
                    Err(RecvTimeoutError::Disconnected) => None,
                },
                None => self.rx.recv().ok(),
            };
            match item {
                Some(Item::Frame(f)) => self.frames.push_back(f),
                Some(Item::Pts(t)) => self.pts.push_back(t),
                Some(Item::Error(e)) => self.errors.push(e),
                None => {
                    self.done = true;
                    let status = self.child.wait().ok();
                    let failed = status.is_some_and(|s| !s.success());
                    if failed || (!self.errors.is_empty() && self.frames.is_empty() && self.pts.is_empty()) {
                        let why = self.errors.last().cloned().unwrap_or_else(|| "FFmpeg failed".into());
                        return Some(Err(anyhow::anyhow!("{}: {}", self.source, why.trim())));
                    }
                    if self.frames.len() != self.pts.len() {
                        return Some(Err(anyhow::anyhow!(
                            "{}: FFmpeg gave {} frames but the times of {}",
                            self.source,
                            self.frames.len(),
                            self.pts.len()
                        )));
                    }
                }
            }
        }
    }
}

impl Drop for Decoder {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_showinfo_lines() {
        let l = "[Parsed_showinfo_1 @ 0x5569ce3f77c0] n:   1 pts:   6144 pts_time:0.48    pos:    16480 fmt:yuv420p";
        assert_eq!(showinfo_pts(l), Some(0.48));
        assert_eq!(showinfo_pts("[Parsed_showinfo_1 @ 0x1] config in time_base: 1/12800, frame_rate: 25/1"), None);
        assert_eq!(showinfo_pts("frame= 1 fps=0.0 time=00:00:00.00"), None);
    }

    #[test]
    fn a_frame_serves_the_tick_nearest_to_it() {
        // 2 ticks/s from 25 frames/s starting at 1.0 s of the source.
        let t = Ticks { first: 1.0, interval: 0.5, half: 0.02, count: None };
        assert_eq!(t.tick_of(1.0), 0);
        assert_eq!(t.tick_of(1.48), 1);
        assert_eq!(t.tick_of(1.52), 1);
        assert_eq!(t.tick_of(0.98), 0);
        // A source gap: the next frame serves a later tick.
        assert_eq!(t.tick_of(3.0), 4);
    }
}
