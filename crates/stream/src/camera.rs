//! `mvassoc camera`: a camera of a live rig (docs/METHOD.md §12.4). It reads
//! a video file (played in real time) or a live stream (`rtsp://`,
//! `http://`, ... through FFmpeg) at the rig's frame rate, finds the
//! persons in each frame with a detector, and publishes the frame messages
//! of §10.2, the image in the rig's object store with `images`.
//!
//! What it guarantees:
//! - each frame number is published once: its message id is
//!   `<rig>/C<n>/<frame>` and, for a file, a restarted camera starts after
//!   the last frame the stream holds for it;
//! - a frame it cannot deliver (the broker refuses it after retries) or
//!   that it drops to keep up with real time is counted and said, never
//!   skipped silently;
//! - a live stream that drops or stalls is opened again with back-off; one
//!   that keeps refusing ends the camera with a one-line error naming it.

use crate::connect::{connect, ensure_frames, Connection};
use crate::names::Rig;
use crate::replay::{frame_message, CameraBoxes};
use crate::schema::{FrameMessage, ImageRef};
use crate::serve::FrameDetector;
use anyhow::{bail, Context, Result};
use async_nats::jetstream::{self, object_store};
use async_nats::HeaderMap;
use mvassoc_geometry::ImageSize;
use mvassoc_video::{decode, probe, DecodeOptions, Ffmpeg, Ticks};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What a camera reads and where it publishes.
pub struct CameraConfig {
    /// The broker.
    pub connection: Connection,
    /// The rig.
    pub rig: Rig,
    /// 1-based camera number.
    pub camera: usize,
    /// A video file, or a stream URL (`rtsp://`, `http://`, `udp://`, ...).
    pub source: String,
    /// Frames per second to publish.
    pub fps: f64,
    /// The calibrated image size, checked against the video's when given.
    pub size: Option<ImageSize>,
    /// The person detector; the messages carry no boxes without one (a
    /// service with `serve --detect` finds them in the images).
    pub detector: Option<Arc<dyn FrameDetector>>,
    /// Upload each frame's image to the rig's object store.
    pub images: bool,
    /// A file: play it in real time (`false`: as fast as it decodes, for tests and backfills).
    pub realtime: bool,
    /// A live stream's frame numbers count from this Unix time at `fps`
    /// (every camera of a rig on one NTP clock numbers its frames alike).
    pub epoch: f64,
    /// A file's frame numbers: tick k is `first_frame + k * frame_step`.
    pub first_frame: u32,
    /// See `first_frame`.
    pub frame_step: u32,
    /// A live stream is given up after this many failed opens in a row.
    pub retries: u32,
    /// A stream with no frame for this long is opened again.
    pub stall: Duration,
    /// Stop after publishing this many frames (`None`: to the end of a file, forever for a stream).
    pub max_frames: Option<u64>,
    /// RTSP over `tcp` (`None`) or `udp`.
    pub rtsp_transport: Option<String>,
}

/// What a camera did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraStats {
    /// Frames published and stored by the broker.
    pub published: u64,
    /// Frames not delivered: the broker refused them after retries.
    pub undelivered: u64,
    /// Frames dropped because the camera fell more than a frame behind real time.
    pub behind: u64,
    /// Frames of a stream whose number had been published already (two
    /// frames in one slot of the rig's clock).
    pub same_slot: u64,
    /// Times the source was opened again.
    pub reopened: u64,
    /// The last frame the stream held for this camera when it started (a restart).
    pub resumed_after: Option<u32>,
    /// Seconds spent detecting, in all.
    pub detect_s: f64,
}

impl CameraStats {
    /// One line for the log.
    pub fn line(&self) -> String {
        let per = if self.published > 0 { self.detect_s * 1e3 / self.published as f64 } else { 0.0 };
        format!(
            "{} published, {} undelivered, {} dropped behind real time, {} in an answered slot, {} reopened, detection {per:.0} ms/frame",
            self.published, self.undelivered, self.behind, self.same_slot, self.reopened
        )
    }
}

/// Whether a source is a stream (a URL) rather than a file.
pub fn is_stream(source: &str) -> bool {
    source.contains("://") && !source.starts_with("file://")
}

/// How late FFmpeg may deliver a frame without the camera being behind:
/// its decoder holds frames back to reorder them (two frames of B-frame
/// delay in H.264, a second at 2 frames/s) and then gives them in bursts.
fn latency_allowance(fps: f64) -> f64 {
    (3.0 / fps).max(2.0)
}

/// Waits before the `attempt`-th reopen (1-based): 0.5 s doubling to 10 s.
fn reopen_delay(attempt: u32) -> Duration {
    Duration::from_millis((500u64 << attempt.saturating_sub(1).min(5)).min(10_000))
}

struct Publisher {
    js: jetstream::Context,
    images: Option<object_store::ObjectStore>,
}

impl Publisher {
    /// Publishes one message and waits for the broker to store it, retrying
    /// a few times; the error is the last failure.
    async fn publish(&self, subject: &str, id: &str, body: Vec<u8>) -> Result<()> {
        let mut last = String::new();
        for attempt in 0..5u32 {
            if attempt > 0 {
                crate::connect::backoff(attempt + 2).await;
            }
            let mut h = HeaderMap::new();
            h.insert("Nats-Msg-Id", id);
            match self.js.publish_with_headers(subject.to_string(), h, body.clone().into()).await {
                Ok(ack) => match tokio::time::timeout(Duration::from_secs(5), ack).await {
                    Ok(Ok(_)) => return Ok(()),
                    Ok(Err(e)) => last = e.to_string(),
                    Err(_) => last = "no acknowledgement in 5 s".into(),
                },
                Err(e) => last = e.to_string(),
            }
        }
        bail!("{last}")
    }

    async fn upload(&self, name: &str, png: &[u8]) -> Result<ImageRef> {
        crate::replay::put_image(self.images.as_ref().context("no image store")?, name, png).await
    }

    /// The last frame number the stream holds for `subject` (`None`: none);
    /// the error says why it cannot be read (a camera without the
    /// permission of docs/DEPLOY.md to read its stream's last message).
    async fn last_frame(&self, rig: &Rig, subject: &str) -> Result<Option<u32>> {
        use async_nats::jetstream::stream::LastRawMessageErrorKind;
        let stream = self.js.get_stream_no_info(rig.frames_stream()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
        match stream.get_last_raw_message_by_subject(subject).await {
            Ok(m) => Ok(serde_json::from_slice::<FrameMessage>(&m.payload).ok().map(|f| f.frame)),
            Err(e) if e.kind() == LastRawMessageErrorKind::NoMessageFound => Ok(None),
            Err(e) => Err(anyhow::anyhow!("{e}")),
        }
    }
}

/// Runs the camera until its file ends, `max_frames` are out, or its stream
/// is given up; returns what it did. `ff`: FFmpeg.
pub fn run_camera(cfg: &CameraConfig, ff: &Ffmpeg) -> Result<CameraStats> {
    anyhow::ensure!(cfg.fps.is_finite() && cfg.fps > 0.0, "--fps {} must be a positive number", cfg.fps);
    anyhow::ensure!(cfg.frame_step >= 1, "--frame-step must be 1 or more");
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    let publisher = rt.block_on(async {
        let js = jetstream::new(connect(&cfg.connection).await?);
        ensure_frames(&js, &cfg.rig).await?;
        let images = if cfg.images { Some(crate::worker::store(&js, &cfg.rig.images_bucket()).await?) } else { None };
        anyhow::Ok(Publisher { js, images })
    })?;
    let subject = cfg.rig.frames_subject(cfg.camera);
    let mut stats = CameraStats::default();
    let stream = is_stream(&cfg.source);
    // A file: its clock and length; where a restart resumes.
    let (file_probe, mut next_tick) = if stream {
        (None, 0)
    } else {
        let p = probe(ff, &cfg.source)?;
        stats.resumed_after = rt.block_on(publisher.last_frame(&cfg.rig, &subject)).unwrap_or_else(|e| {
            eprintln!("camera C{}: cannot read the last frame {subject} holds ({e:#}); starting from the file's start (the broker drops what it has by message id within its 2-minute window)", cfg.camera);
            None
        });
        let next = match stats.resumed_after {
            Some(f) if f >= cfg.first_frame => (f - cfg.first_frame) as u64 / cfg.frame_step as u64 + 1,
            _ => 0,
        };
        (Some(p), next)
    };
    if let (Some(want), Some(p)) = (cfg.size, &file_probe) {
        if (p.width, p.height) != (want.width, want.height) {
            bail!("{}: the video is {}x{} but the calibration of C{} is for {want}", cfg.source, p.width, p.height, cfg.camera);
        }
    }
    let file_epoch = file_probe.as_ref().and_then(|p| p.creation_time.as_deref()).and_then(|t| mvassoc_video::sync::unix_seconds(t).ok());
    let mut last_live: Option<u32> = None;
    let mut failures = 0u32;
    let mut last_said = Instant::now();
    'open: loop {
        if cfg.max_frames.is_some_and(|m| stats.published + stats.undelivered >= m) {
            break;
        }
        let ticks = match &file_probe {
            Some(p) => Ticks { first: p.start_time, interval: 1.0 / cfg.fps, half: 0.5 / p.fps, count: None },
            // A stream's rate is not known before it plays: half a frame of the rig's.
            None => Ticks { first: 0.0, interval: 1.0 / cfg.fps, half: 0.25 / cfg.fps, count: None },
        };
        // A restarted file: from two seconds before the resume point (a key frame).
        let seek = file_probe.as_ref().map(|_| (next_tick as f64 / cfg.fps - 2.0).max(0.0));
        let opts = DecodeOptions { realtime: cfg.realtime && !stream, seek: seek.filter(|s| *s > 0.0), stall: Some(cfg.stall), from_zero: stream, rtsp_transport: cfg.rtsp_transport.clone() };
        let mut frames = match decode(ff, &cfg.source, ticks, &opts) {
            Ok(d) => d,
            Err(e) if stream => {
                failures += 1;
                if failures > cfg.retries {
                    bail!("{}: gave up after {} tries: {e:#}", cfg.source, failures);
                }
                std::thread::sleep(reopen_delay(failures));
                stats.reopened += 1;
                continue;
            }
            Err(e) => return Err(e),
        };
        // Real time is the first frame's arrival plus the source's time since it.
        let mut clock: Option<(Instant, f64)> = None;
        let mut stream_anchor: Option<f64> = None;
        let mut got_any = false;
        loop {
            let f = match frames.next() {
                Some(Ok(f)) => f,
                Some(Err(e)) if stream => {
                    eprintln!("camera C{}: {e:#}; opening it again", cfg.camera);
                    break;
                }
                Some(Err(e)) => return Err(e),
                None if stream => {
                    eprintln!("camera C{}: {}: the stream ended; opening it again", cfg.camera, cfg.source);
                    break;
                }
                None => break 'open,
            };
            if !got_any {
                got_any = true;
                failures = 0;
            }
            if let Some(want) = cfg.size {
                if f.image.dimensions() != (want.width, want.height) {
                    bail!("{}: frames are {}x{} but the calibration of C{} is for {want}", cfg.source, f.image.width(), f.image.height(), cfg.camera);
                }
            }
            let now = Instant::now();
            let (t0, pts0) = *clock.get_or_insert((now, f.pts));
            let late = now.duration_since(t0).as_secs_f64() - (f.pts - pts0) - latency_allowance(cfg.fps);
            let (frame, wall) = if stream {
                // Numbered by the wall clock at the first frame after each
                // open, then by the stream's own times (which do not jitter).
                let unix = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
                let anchor = *stream_anchor.get_or_insert_with(|| ((unix - cfg.epoch) * cfg.fps).round() - f.tick as f64);
                let n = anchor + f.tick as f64;
                anyhow::ensure!((0.0..=u32::MAX as f64).contains(&n), "--epoch: frame numbers of this stream would be {n}, outside 0..2^32");
                (n as u32, Some(cfg.epoch + n / cfg.fps))
            } else {
                if f.tick < next_tick {
                    continue; // before the resume point (the seek lands on a key frame before it)
                }
                let n = cfg.first_frame as u64 + f.tick * cfg.frame_step as u64;
                anyhow::ensure!(n <= u32::MAX as u64, "{}: frame number {n} is past 2^32", cfg.source);
                let media = f.pts - file_probe.as_ref().map_or(0.0, |p| p.start_time);
                (n as u32, file_epoch.map(|e| e + media))
            };
            if !stream {
                next_tick = f.tick + 1;
            }
            if stream && last_live.is_some_and(|l| frame <= l) {
                stats.same_slot += 1;
                eprintln!("camera C{}: frame {frame} again (its slot of the rig's clock is answered); not sent", cfg.camera);
                continue;
            }
            if (cfg.realtime || stream) && late > 1.0 / cfg.fps {
                stats.behind += 1;
                eprintln!("camera C{}: frame {frame} dropped: {:.2} s behind real time", cfg.camera, late);
                continue;
            }
            let started = Instant::now();
            let boxes = match &cfg.detector {
                Some(d) => d.detect(&f.image).map_err(|e| anyhow::anyhow!("{}: frame {frame}: {e}", cfg.source))?,
                None => Vec::new(),
            };
            stats.detect_s += started.elapsed().as_secs_f64();
            let size = ImageSize::new(f.image.width(), f.image.height());
            let cam = CameraBoxes {
                camera: cfg.camera,
                boxes: boxes.iter().map(|b| b.0).collect(),
                conf: cfg.detector.as_ref().map(|_| boxes.iter().map(|b| b.1).collect()),
                image: None,
            };
            let result: Result<()> = rt.block_on(async {
                let image = if cfg.images {
                    let png = mvassoc_video::ingest::png(&f.image)?;
                    Some(publisher.upload(&format!("C{}/{frame:08}.png", cfg.camera), &png).await?)
                } else {
                    None
                };
                let mut m = frame_message(&cfg.rig, size, frame, &cam, image);
                m.time = wall.map(mvassoc_video::sync::iso);
                publisher.publish(&subject, &cfg.rig.frame_msg_id(cfg.camera, frame), serde_json::to_vec(&m)?).await
            });
            match result {
                Ok(()) => stats.published += 1,
                Err(e) => {
                    stats.undelivered += 1;
                    eprintln!("camera C{}: frame {frame} not delivered: {e:#}", cfg.camera);
                }
            }
            if stream {
                last_live = Some(frame);
            }
            if last_said.elapsed() > Duration::from_secs(10) {
                eprintln!("camera C{}: {}", cfg.camera, stats.line());
                last_said = Instant::now();
            }
            if cfg.max_frames.is_some_and(|m| stats.published + stats.undelivered >= m) {
                break 'open;
            }
        }
        // A stream that dropped: open it again, after a pause when it gave nothing.
        drop(frames);
        if !got_any {
            failures += 1;
            if failures > cfg.retries {
                bail!("{}: gave up after {} tries without a frame", cfg.source, failures);
            }
        }
        std::thread::sleep(reopen_delay(failures.max(1)));
        stats.reopened += 1;
    }
    Ok(stats)
}
