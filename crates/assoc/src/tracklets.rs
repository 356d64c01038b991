//! Per-view tracklets for the multi-frame metric M5 (docs/METHOD.md §1.7.3): each view's
//! boxes are linked between consecutive annotated frames by optimal
//! assignment on 1 - IoU, keeping links with IoU >= a gate (0.3). Ground-truth
//! ids are never used.

use crate::bayes::{BoxedMatches, Masses};
use crate::{assign, AffinityMatrix};
use mvassoc_geometry::PixelBox;

/// The IoU gate of docs/METHOD.md §1.7.3.
pub const DEFAULT_MIN_IOU: f64 = 0.3;

/// Tracklet ids of every box of one view over a sequence of frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Tracklets {
    /// `ids[t][i]`: tracklet of box i at frame t.
    pub ids: Vec<Vec<usize>>,
}

impl Tracklets {
    /// Links boxes frame to frame. Maximising total IoU is the same
    /// assignment as minimising total 1 - IoU over the assigned pairs.
    pub fn link(frames: &[Vec<PixelBox>], min_iou: f64) -> Self {
        let mut next = 0usize;
        let mut ids: Vec<Vec<usize>> = Vec::with_capacity(frames.len());
        for (t, boxes) in frames.iter().enumerate() {
            let mut cur = vec![usize::MAX; boxes.len()];
            if t > 0 {
                let prev = &frames[t - 1];
                let iou = AffinityMatrix::from_fn(prev.len(), boxes.len(), |i, j| prev[i].iou(&boxes[j]));
                for a in assign(&iou, min_iou, |_, _| true).expect("IoU is finite") {
                    cur[a.j] = ids[t - 1][a.i];
                }
            }
            for id in cur.iter_mut().filter(|id| **id == usize::MAX) {
                *id = next;
                next += 1;
            }
            ids.push(cur);
        }
        Self { ids }
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.ids.len()
    }
    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// For each box at frame `from`, the box at frame `to` on the same
    /// tracklet, if any.
    pub fn map(&self, from: usize, to: usize) -> Vec<Option<usize>> {
        self.ids[from].iter().map(|id| self.ids[to].iter().position(|x| x == id)).collect()
    }
}

/// M5's masses for frame `t` of a pair: the masses of frames t-K..t+K
/// (clamped to the sequence), each box mapped to the box of frame t on the
/// same tracklet in its view (docs/METHOD.md §1.7.3). `matches[s]`,
/// `tracks_a.ids[s]` and `tracks_b.ids[s]` describe the same frame s (0-based
/// position in the run); `window` is K, and K = 0 gives frame t's own (M4) masses.
pub fn window_masses(
    matches: &[BoxedMatches],
    tracks_a: &Tracklets,
    tracks_b: &Tracklets,
    t: usize,
    window: usize,
    theta: f64,
    sigma: f64,
) -> Masses {
    let mut m = Masses::zeros(matches[t].n_a, matches[t].n_b);
    let lo = t.saturating_sub(window);
    let hi = (t + window).min(matches.len() - 1);
    for (s, frame) in matches.iter().enumerate().take(hi + 1).skip(lo) {
        let (ma, mb) = (tracks_a.map(s, t), tracks_b.map(s, t));
        frame.add_masses(theta, sigma, &mut m, Some(&ma), Some(&mb));
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use mvassoc_geometry::Homography;
    use mvassoc_correspondence::Correspondence;

    fn bx(x: f64) -> PixelBox {
        PixelBox { xmin: x, ymin: 0.0, xmax: x + 10.0, ymax: 30.0 }
    }

    #[test]
    fn links_moving_boxes_and_starts_new_tracklets() {
        // Frame 0: boxes at 0 and 100. Frame 1: moved by 2 px, listed in the
        // other order, plus a newcomer at 300. Frame 2: box at 100 jumps away.
        let frames = vec![vec![bx(0.0), bx(100.0)], vec![bx(102.0), bx(2.0), bx(300.0)], vec![bx(4.0), bx(500.0)]];
        let t = Tracklets::link(&frames, DEFAULT_MIN_IOU);
        assert_eq!(t.ids[0], vec![0, 1]);
        assert_eq!(t.ids[1], vec![1, 0, 2]);
        assert_eq!(t.ids[2][0], 0);
        assert!(t.ids[2][1] > 2, "a jump breaks the tracklet");
        assert_eq!(t.map(0, 1), vec![Some(1), Some(0)]);
        assert_eq!(t.map(2, 0), vec![Some(0), None]);
    }

    #[test]
    fn m5_sums_masses_along_tracklets() {
        // One person per view over 3 frames, the box order flipping in view b.
        let fa = vec![vec![bx(0.0), bx(100.0)], vec![bx(1.0), bx(101.0)], vec![bx(2.0), bx(102.0)]];
        let fb = vec![vec![bx(0.0), bx(100.0)], vec![bx(101.0), bx(1.0)], vec![bx(2.0), bx(102.0)]];
        let (ta, tb) = (Tracklets::link(&fa, 0.3), Tracklets::link(&fb, 0.3));
        let h = Homography(nalgebra::Matrix3::identity());
        // Each frame: one correspondence from a's box at x≈0 to b's box at x≈0.
        let matches: Vec<BoxedMatches> = (0..3)
            .map(|t| {
                let c = Correspondence { pa: [5.0 + t as f32, 5.0], pb: [5.0 + t as f32, 5.0], confidence: 0.5 };
                BoxedMatches::new(&[c], &fa[t], &fb[t], &h)
            })
            .collect();
        let m = window_masses(&matches, &ta, &tb, 1, 2, 0.0, 0.0);
        // At frame 1, person "x≈0" is box 0 in a and box 1 in b: all three
        // frames' mass lands on (0, 1).
        assert!((m.w(0, 1) - 1.5).abs() < 1e-6, "{m:?}");
        assert_eq!(m.w(0, 0), 0.0);
        assert!((m.w_a[0] - 1.5).abs() < 1e-6 && (m.w_b[1] - 1.5).abs() < 1e-6);
        // A window of 0 is M4.
        let m0 = window_masses(&matches, &ta, &tb, 1, 0, 0.0, 0.0);
        assert_eq!(m0, matches[1].masses(0.0, 0.0));
    }
}
