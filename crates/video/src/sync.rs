//! Cameras in time: how each camera's recording maps to the rig's clock
//! (`--sync`), and the ticks of the rig's frame rate every camera has.
//!
//! Camera `c`'s *media time* is a frame's presentation time minus the
//! stream's first one (0 at its first frame). Its *offset* `o_c` says where
//! rig time 0 is in it: an event at rig time `t` is at media time `t + o_c`.

use crate::ffmpeg::Probe;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use time::format_description::well_known::Rfc3339;
use time::OffsetDateTime;

/// How the cameras' clocks are aligned.
#[derive(Clone, Debug, PartialEq)]
pub enum Sync {
    /// The recordings' own clocks: their `creation_time` when every source
    /// has one, else their presentation timestamps as one shared clock (a
    /// recorder that stamps wall time, RTSP with a common NTP clock).
    Timestamps,
    /// Offsets in seconds per camera (1-based): `C2=+0.40` says that camera
    /// 2's recording shows an event 0.40 s later than camera 1's would (it
    /// started 0.40 s earlier). Cameras not named have offset 0.
    Offsets(Vec<(usize, f64)>),
}

impl std::str::FromStr for Sync {
    type Err = String;

    /// `timestamps`, or `offsets:C2=+0.40,C3=-0.12`.
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "timestamps" {
            return Ok(Sync::Timestamps);
        }
        let Some(list) = s.strip_prefix("offsets:") else {
            return Err(format!("'{s}' is neither 'timestamps' nor 'offsets:C2=+0.40,...'"));
        };
        let mut out: Vec<(usize, f64)> = Vec::new();
        for item in list.split(',').filter(|x| !x.trim().is_empty()) {
            let (c, v) = item.split_once('=').ok_or_else(|| format!("'{item}' is not C<n>=SECONDS"))?;
            let cam = c.trim().trim_start_matches(['C', 'c']).parse::<usize>().ok().filter(|n| *n >= 1).ok_or_else(|| format!("'{c}' is not a camera (C1, C2, ...)"))?;
            let sec = v.trim().parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| format!("'{v}' is not a number of seconds"))?;
            if out.iter().any(|(k, _)| *k == cam) {
                return Err(format!("C{cam} is given twice"));
            }
            out.push((cam, sec));
        }
        Ok(Sync::Offsets(out))
    }
}

/// One camera's recording on the rig's clock.
#[derive(Clone, Debug, Serialize)]
pub struct CameraTime {
    /// 1-based camera number.
    pub camera: usize,
    /// The source it was read from.
    pub source: String,
    /// Media time at rig time 0 (seconds).
    pub offset_s: f64,
    /// The stream's first presentation time (seconds).
    pub start_pts: f64,
    /// The source's frame rate.
    pub source_fps: f64,
    /// The recording's duration in seconds, when known.
    pub duration_s: Option<f64>,
}

impl CameraTime {
    /// The source presentation time of rig time `t`.
    pub fn pts_at(&self, t: f64) -> f64 {
        self.start_pts + t + self.offset_s
    }
}

/// The rig's clock over several recordings: ticks at `fps` from `start`
/// (rig seconds), `count` of them.
#[derive(Clone, Debug, Serialize)]
pub struct Timeline {
    /// How the cameras were aligned (`timestamps` or `offsets`).
    pub sync: String,
    /// Rig time of the first tick (seconds).
    pub start_s: f64,
    /// The wall-clock time of rig time 0, when the recordings said it.
    pub epoch: Option<String>,
    /// Ticks per second.
    pub fps: f64,
    /// Number of ticks.
    pub count: u64,
    /// Every camera.
    pub cameras: Vec<CameraTime>,
}

fn parse_time(camera: usize, s: &str) -> Result<OffsetDateTime> {
    OffsetDateTime::parse(s, &Rfc3339).with_context(|| format!("C{camera}: creation_time '{s}' is not an ISO 8601 time"))
}

/// The wall-clock time of a Unix time in seconds, ISO 8601 with milliseconds.
pub fn iso(unix_s: f64) -> String {
    let ns = (unix_s * 1e9).round() as i128;
    OffsetDateTime::from_unix_timestamp_nanos(ns)
        .ok()
        .and_then(|t| t.format(&Rfc3339).ok())
        .unwrap_or_default()
}

/// Seconds since the Unix epoch of an ISO 8601 time.
pub fn unix_seconds(s: &str) -> Result<f64> {
    let t = OffsetDateTime::parse(s, &Rfc3339).with_context(|| format!("'{s}' is not an ISO 8601 time (e.g. 2026-12-18T12:00:00Z)"))?;
    Ok(t.unix_timestamp_nanos() as f64 / 1e9)
}

/// Aligns the cameras (`sources`: 1-based camera, source, its probe) and
/// picks the ticks every camera has: from the latest camera's first frame
/// plus `start` seconds, for `duration` seconds or to the earliest end,
/// at `fps` (`every`: every N-th source frame of the first camera instead).
pub fn timeline(sources: &[(usize, String, Probe)], sync: &Sync, fps: Option<f64>, every: Option<u32>, start: f64, duration: Option<f64>) -> Result<Timeline> {
    let Some(first) = sources.first() else { bail!("no cameras") };
    let fps = match (fps, every) {
        (Some(f), None) => f,
        (None, Some(n)) => first.2.fps / n.max(1) as f64,
        (None, None) => first.2.fps,
        (Some(_), Some(_)) => bail!("--fps and --every exclude each other"),
    };
    anyhow::ensure!(fps.is_finite() && fps > 0.0, "--fps {fps} must be a positive number");
    anyhow::ensure!(start.is_finite() && start >= 0.0, "--start {start} must be 0 or more seconds");
    let mut epoch = None;
    let offsets: Vec<f64> = match sync {
        Sync::Offsets(list) => {
            for (c, _) in list {
                anyhow::ensure!(sources.iter().any(|s| s.0 == *c), "--sync: C{c} is not one of the --video cameras");
            }
            sources.iter().map(|(c, _, _)| list.iter().find(|x| x.0 == *c).map_or(0.0, |x| x.1)).collect()
        }
        Sync::Timestamps => {
            let with: Vec<_> = sources.iter().filter(|s| s.2.creation_time.is_some()).collect();
            if with.len() == sources.len() {
                // Wall-clock times of each recording's media time 0; rig time 0
                // is the first camera's.
                let walls = sources
                    .iter()
                    .map(|(c, _, p)| parse_time(*c, p.creation_time.as_deref().unwrap_or_default()).map(|t| t.unix_timestamp_nanos() as f64 / 1e9))
                    .collect::<Result<Vec<f64>>>()?;
                epoch = Some(iso(walls[0]));
                walls.iter().map(|w| walls[0] - w).collect()
            } else if with.is_empty() {
                // One presentation clock: rig time t is the same pts everywhere.
                sources.iter().map(|(_, _, p)| first.2.start_time - p.start_time).collect()
            } else {
                let missing: Vec<String> = sources.iter().filter(|s| s.2.creation_time.is_none()).map(|s| format!("C{}", s.0)).collect();
                bail!("--sync timestamps: {} have no creation_time while the others do; give --sync offsets:...", missing.join(","));
            }
        }
    };
    let cameras: Vec<CameraTime> = sources
        .iter()
        .zip(&offsets)
        .map(|((c, src, p), &o)| CameraTime { camera: *c, source: src.clone(), offset_s: o, start_pts: p.start_time, source_fps: p.fps, duration_s: p.duration })
        .collect();
    // Every camera has frames from rig time -o_c (its media time 0) to d_c - o_c.
    let start_s = cameras.iter().map(|c| -c.offset_s).fold(f64::NEG_INFINITY, f64::max) + start;
    let end = cameras.iter().filter_map(|c| c.duration_s.map(|d| d - c.offset_s)).fold(f64::INFINITY, f64::min);
    let end = duration.map_or(end, |d| end.min(start_s + d));
    anyhow::ensure!(end.is_finite(), "the recordings do not say their durations; give --duration");
    // A tick is kept when its time is before the end (half a source frame of slack).
    let slack = cameras.iter().map(|c| 0.5 / c.source_fps).fold(0.0, f64::max);
    let count = if end + slack <= start_s { 0 } else { ((end - start_s - slack) * fps).floor() as u64 + 1 };
    let count = if let Some(d) = duration { count.min((d * fps).ceil() as u64) } else { count };
    anyhow::ensure!(count > 0, "the recordings have no common time after --start {start} s (first common rig time {start_s:.3} s, end {end:.3} s)");
    let sync = match sync {
        Sync::Timestamps if epoch.is_some() => "timestamps (creation_time)".into(),
        Sync::Timestamps => "timestamps (presentation times)".into(),
        Sync::Offsets(_) => "offsets".into(),
    };
    Ok(Timeline { sync, start_s, epoch, fps, count, cameras })
}

impl Timeline {
    /// Camera `k`'s ticks (index into `cameras`).
    pub fn ticks(&self, k: usize) -> crate::decode::Ticks {
        let c = &self.cameras[k];
        crate::decode::Ticks { first: c.pts_at(self.start_s), interval: 1.0 / self.fps, half: 0.5 / c.source_fps, count: Some(self.count) }
    }

    /// Rig time of tick `k`.
    pub fn time(&self, k: u64) -> f64 {
        self.start_s + k as f64 / self.fps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn probe(fps: f64, start: f64, duration: f64, creation: Option<&str>) -> Probe {
        Probe { codec: "h264".into(), width: 64, height: 48, fps, start_time: start, duration: Some(duration), frames: None, creation_time: creation.map(str::to_string) }
    }

    #[test]
    fn parses_sync() {
        assert_eq!("timestamps".parse::<Sync>(), Ok(Sync::Timestamps));
        assert_eq!("offsets:C2=+0.40,C3=-0.1".parse::<Sync>(), Ok(Sync::Offsets(vec![(2, 0.4), (3, -0.1)])));
        assert!("offsets:C2=x".parse::<Sync>().unwrap_err().contains("'x' is not a number"));
        assert!("offsets:C2=1,C2=2".parse::<Sync>().unwrap_err().contains("twice"));
        assert!("nearest".parse::<Sync>().is_err());
    }

    #[test]
    fn offsets_start_where_every_camera_has_frames() {
        // C2 started 0.4 s before C1: rig time 0 is its media time 0.4.
        let s = vec![(1, "a".into(), probe(10.0, 0.0, 10.0, None)), (2, "b".into(), probe(10.0, 0.0, 10.0, None))];
        let t = timeline(&s, &Sync::Offsets(vec![(2, 0.4)]), Some(2.0), None, 0.0, None).unwrap();
        assert_eq!(t.start_s, 0.0);
        // C2 ends at rig time 9.6: ticks 0, 0.5, ..., 9.5.
        assert_eq!(t.count, 20);
        assert!((t.ticks(1).first - 0.4).abs() < 1e-12);
        // C2 started 0.4 s after C1: the first common rig time is 0.4.
        let t = timeline(&s, &Sync::Offsets(vec![(2, -0.4)]), Some(2.0), None, 0.0, Some(3.0)).unwrap();
        assert!((t.start_s - 0.4).abs() < 1e-12);
        assert_eq!(t.count, 6);
        assert!((t.ticks(0).first - 0.4).abs() < 1e-12 && t.ticks(1).first.abs() < 1e-12);
        assert!(timeline(&s, &Sync::Offsets(vec![(5, 0.4)]), Some(2.0), None, 0.0, None).unwrap_err().to_string().contains("C5"));
    }

    #[test]
    fn timestamps_use_creation_times_or_one_presentation_clock() {
        let s = vec![
            (1, "a".into(), probe(25.0, 0.0, 10.0, Some("2026-12-18T12:00:00.000000Z"))),
            (2, "b".into(), probe(25.0, 0.0, 10.0, Some("2026-12-18T12:00:00.400000Z"))),
        ];
        let t = timeline(&s, &Sync::Timestamps, Some(2.0), None, 0.0, None).unwrap();
        // C2 began 0.4 s later: rig time 0.4 is its media time 0.
        assert!((t.cameras[1].offset_s + 0.4).abs() < 1e-6);
        assert!((t.start_s - 0.4).abs() < 1e-6);
        assert_eq!(t.epoch.as_deref(), Some("2026-12-18T12:00:00Z"));
        let s = vec![(1, "a".into(), probe(25.0, 1.4, 10.0, None)), (2, "b".into(), probe(25.0, 2.0, 10.0, None))];
        let t = timeline(&s, &Sync::Timestamps, Some(2.0), None, 0.0, None).unwrap();
        // The same pts everywhere: rig time 0.6 is pts 2.0 in both.
        assert!((t.cameras[0].pts_at(0.6) - 2.0).abs() < 1e-9 && (t.cameras[1].pts_at(0.6) - 2.0).abs() < 1e-9);
        assert!((t.start_s - 0.6).abs() < 1e-9);
    }
}
