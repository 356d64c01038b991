//! Frame assembly (docs/METHOD.md §10.3): the cameras' messages of one frame
//! gathered into one frame, which proceeds when every expected camera has
//! arrived, or once the wait after its first camera has passed.
//!
//! **Time is the broker's.** Each message carries the time the broker stored
//! it. A frame's deadline is its first message's time plus the wait; the
//! frame closes when a message stored after the deadline arrives (the stream
//! is in storage order, so nothing within the wait can still come), or, when
//! the consumer has caught up and no message comes, when the clock passes the
//! deadline ([`Assembler::tick`]). So a restarted service that reads the same
//! messages again assembles the same frames.
//!
//! Frames are answered in frame order: a frame waits behind an earlier one
//! still open. A message for a frame at or before the last one answered is
//! `late`; a second message from one camera for one open frame is a
//! `duplicate` (the stream already drops exact repeats by message id). A
//! camera missing from [`ABSENT_AFTER`] frames in a row is not waited for
//! until it sends again, so a dead camera costs the wait only a few times.

use crate::schema::{CameraFrame, ImageRef};
use mvassoc_pipeline::appearance::{Colours, FrameColours};
use mvassoc_geometry::PixelBox;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Frames in a row a camera may miss before frames stop waiting for it.
pub const ABSENT_AFTER: u32 = 3;

/// What one camera sent for a frame: its boxes `[x0, y0, x1, y1]` and their confidences.
pub type Sent = (Vec<[f64; 4]>, Vec<f64>);

/// A frame ready for the association.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Assembled {
    /// The frame number.
    pub frame: u32,
    /// Per camera (0-based): its boxes and their confidences, `None` when it
    /// sent nothing for the frame.
    pub cameras: Vec<Option<Sent>>,
    /// Whether the frame closed because the wait ran out (some expected
    /// camera missing) rather than complete.
    pub timed_out: bool,
    /// Per camera (0-based): the image it named, if any (the methods that
    /// match pixels need it).
    #[serde(default)]
    pub images: Vec<Option<ImageRef>>,
    /// Per camera (0-based): its boxes' colours, when they were read from its image.
    #[serde(default)]
    pub colours: Vec<Option<Vec<Option<Colours>>>>,
}

impl Assembled {
    /// The boxes' colours per camera as the association takes them (a
    /// camera without colours has none); `None` when no camera has any.
    pub fn frame_colours(&self) -> Option<FrameColours> {
        self.colours.iter().any(Option::is_some).then(|| {
            (0..self.cameras.len()).map(|c| self.colours.get(c).cloned().flatten().unwrap_or_default()).collect()
        })
    }

    /// 1-based cameras present.
    pub fn present(&self) -> Vec<usize> {
        (0..self.cameras.len()).filter(|&c| self.cameras[c].is_some()).map(|c| c + 1).collect()
    }
    /// 1-based cameras missing.
    pub fn missing(&self) -> Vec<usize> {
        (0..self.cameras.len()).filter(|&c| self.cameras[c].is_none()).map(|c| c + 1).collect()
    }
    /// The boxes per camera as the association takes them.
    pub fn boxes(&self) -> Vec<Option<Vec<PixelBox>>> {
        self.cameras
            .iter()
            .map(|c| c.as_ref().map(|(b, _)| b.iter().map(|b| PixelBox { xmin: b[0], ymin: b[1], xmax: b[2], ymax: b[3] }).collect()))
            .collect()
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Open {
    /// Broker time of the frame's first message, ms since the Unix epoch.
    first_ms: i64,
    cameras: Vec<Option<Sent>>,
    #[serde(default)]
    images: Vec<Option<ImageRef>>,
    #[serde(default)]
    colours: Vec<Option<Vec<Option<Colours>>>>,
}

/// The assembler's whole state (it is checkpointed with the associator's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Assembler {
    cameras: usize,
    max_wait_ms: i64,
    open: BTreeMap<u32, Open>,
    last_answered: Option<u32>,
    /// Per camera: frames in a row closed without it.
    misses: Vec<u32>,
}

impl Assembler {
    /// An assembler for a rig of `cameras` cameras.
    pub fn new(cameras: usize, max_wait_ms: u64) -> Self {
        Self { cameras, max_wait_ms: max_wait_ms as i64, open: BTreeMap::new(), last_answered: None, misses: vec![0; cameras] }
    }

    /// The last frame answered.
    pub fn last_answered(&self) -> Option<u32> {
        self.last_answered
    }

    /// Frames open (waiting for cameras).
    pub fn open_frames(&self) -> usize {
        self.open.len()
    }

    /// Takes one camera's message, stored by the broker at `ms`; returns the
    /// frames that it lets proceed, in frame order, or the reason to
    /// dead-letter it.
    pub fn offer(&mut self, f: CameraFrame, ms: i64) -> Result<Vec<Assembled>, String> {
        let c = f.camera - 1;
        debug_assert!(c < self.cameras, "validated by parse_frame");
        // A camera that sends has rejoined, even when this message is late.
        self.misses[c] = 0;
        if let Some(last) = self.last_answered.filter(|&l| f.frame <= l) {
            return Err(format!("late: camera {} frame {} arrived after frame {last} was answered", f.camera, f.frame));
        }
        let n = self.cameras;
        let open = self.open.entry(f.frame).or_insert_with(|| Open { first_ms: ms, cameras: vec![None; n], images: vec![None; n], colours: vec![None; n] });
        if open.cameras[c].is_some() {
            return Err(format!("duplicate: camera {} already sent frame {}", f.camera, f.frame));
        }
        open.cameras[c] = Some((f.boxes.iter().map(|b| [b.xmin, b.ymin, b.xmax, b.ymax]).collect(), f.conf));
        open.images.resize(n, None);
        open.images[c] = f.image;
        open.colours.resize(n, None);
        open.colours[c] = f.colours;
        Ok(self.close(ms))
    }

    /// With no message arriving: the frames whose wait has passed by the
    /// broker-clock time `now_ms` (call it only once every message stored
    /// before `now_ms` has been offered).
    pub fn tick(&mut self, now_ms: i64) -> Vec<Assembled> {
        self.close(now_ms)
    }

    fn expected(&self, c: usize) -> bool {
        self.misses[c] < ABSENT_AFTER
    }

    /// Closes, in frame order, the first open frames that are complete or
    /// past their deadline at `now_ms`.
    fn close(&mut self, now_ms: i64) -> Vec<Assembled> {
        let mut out = Vec::new();
        while let Some((&frame, open)) = self.open.first_key_value() {
            let complete = (0..self.cameras).all(|c| open.cameras[c].is_some() || !self.expected(c));
            let expired = now_ms > open.first_ms + self.max_wait_ms;
            if !complete && !expired {
                break;
            }
            let open = self.open.remove(&frame).expect("first key exists");
            for (c, v) in open.cameras.iter().enumerate() {
                self.misses[c] = if v.is_some() { 0 } else { self.misses[c].saturating_add(1) };
            }
            self.last_answered = Some(frame);
            let mut images = open.images;
            images.resize(self.cameras, None);
            let mut colours = open.colours;
            colours.resize(self.cameras, None);
            out.push(Assembled { frame, cameras: open.cameras, timed_out: !complete, images, colours });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cf(camera: usize, frame: u32) -> CameraFrame {
        let image = Some(ImageRef { object: format!("C{camera}/{frame:08}.png"), sha256: "0".repeat(64) });
        CameraFrame { camera, frame, boxes: vec![PixelBox { xmin: 1.0, ymin: 2.0, xmax: 3.0, ymax: 4.0 }], conf: vec![0.5], image, colours: None }
    }

    #[test]
    fn a_frame_proceeds_when_every_camera_is_in() {
        let mut a = Assembler::new(3, 500);
        assert!(a.offer(cf(2, 7), 0).unwrap().is_empty());
        assert!(a.offer(cf(1, 7), 10).unwrap().is_empty());
        let done = a.offer(cf(3, 7), 20).unwrap();
        assert_eq!(done.len(), 1);
        assert_eq!((done[0].frame, done[0].present(), done[0].timed_out), (7, vec![1, 2, 3], false));
        assert_eq!(done[0].boxes()[0].as_ref().unwrap()[0], PixelBox { xmin: 1.0, ymin: 2.0, xmax: 3.0, ymax: 4.0 });
        assert_eq!(done[0].images.iter().map(|i| i.as_ref().unwrap().object.clone()).collect::<Vec<_>>(), ["C1/00000007.png", "C2/00000007.png", "C3/00000007.png"]);
    }

    #[test]
    fn the_colours_serve_read_go_with_their_camera_through_a_checkpoint() {
        let mut a = Assembler::new(3, 500);
        let red = vec![Some(Colours::flat([200, 10, 10]))];
        assert!(a.offer(CameraFrame { colours: Some(red.clone()), ..cf(2, 4) }, 0).unwrap().is_empty());
        assert!(a.offer(cf(1, 4), 1).unwrap().is_empty());
        // The open frame is checkpointed with its colours.
        let mut a: Assembler = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
        let done = a.offer(cf(3, 4), 2).unwrap();
        let c = done[0].frame_colours().expect("camera 2 has colours");
        assert_eq!(c, vec![Vec::new(), red, Vec::new()], "camera 2's colours, none for the others");
        // No camera with colours: none for the frame.
        let mut b = Assembler::new(1, 500);
        assert_eq!(b.offer(cf(1, 1), 0).unwrap()[0].frame_colours(), None);
    }

    #[test]
    fn out_of_order_frames_are_answered_in_frame_order() {
        let mut a = Assembler::new(2, 500);
        assert!(a.offer(cf(1, 9), 0).unwrap().is_empty());
        assert!(a.offer(cf(1, 8), 1).unwrap().is_empty());
        assert_eq!(a.offer(cf(2, 8), 2).unwrap()[0].frame, 8);
        assert_eq!(a.offer(cf(2, 9), 3).unwrap()[0].frame, 9);
    }

    #[test]
    fn an_earlier_open_frame_holds_back_a_later_complete_one() {
        let mut a = Assembler::new(2, 500);
        assert!(a.offer(cf(1, 5), 0).unwrap().is_empty());
        assert!(a.offer(cf(2, 6), 10).unwrap().is_empty());
        assert!(a.offer(cf(1, 6), 20).unwrap().is_empty(), "6 is complete but 5 is still open");
        let done = a.offer(cf(2, 5), 30).unwrap();
        assert_eq!(done.iter().map(|d| d.frame).collect::<Vec<_>>(), vec![5, 6]);
    }

    #[test]
    fn late_duplicate_and_missing_cameras() {
        let mut a = Assembler::new(3, 500);
        a.offer(cf(1, 1), 0).unwrap();
        assert!(a.offer(cf(1, 1), 5).unwrap_err().starts_with("duplicate: camera 1 already sent frame 1"));
        a.offer(cf(2, 1), 10).unwrap();
        // Camera 3 never comes: nothing before the deadline, then the frame goes without it.
        assert!(a.tick(500).is_empty());
        let done = a.tick(501);
        assert_eq!((done[0].present(), done[0].missing(), done[0].timed_out), (vec![1, 2], vec![3], true));
        assert!(done[0].images[2].is_none() && done[0].images[0].is_some(), "a missing camera has no image");
        // Its message after the answer is late.
        assert!(a.offer(cf(3, 1), 600).unwrap_err().starts_with("late: camera 3 frame 1 arrived after frame 1 was answered"));
        assert!(a.offer(cf(1, 0), 600).unwrap_err().starts_with("late:"));
        // A message stored past an open frame's deadline closes it (the stream is in order).
        a.offer(cf(1, 2), 1000).unwrap();
        let done = a.offer(cf(1, 3), 1600).unwrap();
        assert_eq!(done.iter().map(|d| (d.frame, d.present())).collect::<Vec<_>>(), vec![(2, vec![1])]);
    }

    #[test]
    fn a_silent_camera_stops_being_waited_for_and_rejoins() {
        let mut a = Assembler::new(2, 500);
        let mut t = 0;
        for frame in 0..ABSENT_AFTER {
            a.offer(cf(1, frame), t).unwrap();
            assert_eq!(a.tick(t + 501).len(), 1, "frame {frame} waits for camera 2");
            t += 1000;
        }
        // Now camera 2 is absent: the next frame proceeds with camera 1 alone, at once.
        let done = a.offer(cf(1, 10), t).unwrap();
        assert_eq!((done[0].frame, done[0].timed_out), (10, false));
        // Camera 2 sends again: it is waited for from the next frame on.
        assert!(a.offer(cf(2, 11), t + 10).unwrap().is_empty(), "camera 1 is still expected");
        assert_eq!(a.offer(cf(1, 11), t + 20).unwrap()[0].present(), vec![1, 2]);
        assert!(a.offer(cf(1, 12), t + 30).unwrap().is_empty(), "camera 2 is expected again");
        assert_eq!(a.open_frames(), 1);
    }

    #[test]
    fn the_state_round_trips_through_json() {
        let mut a = Assembler::new(3, 500);
        a.offer(cf(1, 4), 0).unwrap();
        a.offer(cf(3, 5), 1).unwrap();
        let text = serde_json::to_string(&a).unwrap();
        let mut b: Assembler = serde_json::from_str(&text).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.offer(cf(2, 4), 2), b.offer(cf(2, 4), 2));
        assert_eq!(a.tick(10_000), b.tick(10_000));
    }
}
