//! Global identities over time (docs/METHOD.md §9.2): the persons associated
//! across the views of each frame are tracked on the ground plane, so the same
//! person keeps one id from frame to frame.
//!
//! Each track keeps its last ground position and a smoothed velocity. At every
//! frame the tracks alive (seen within the last `window` steps) are matched
//! one-to-one to the frame's persons by the Hungarian method with an explicit
//! "unmatched" option: a track and a person pair only when the person lies
//! within the gate of the track's predicted position, `gate + speed · gap`
//! (gap = steps since the track was last seen), and the assignment maximises
//! `Σ 1 − (d / gate_gap)²`. A person left over starts a new track (a new id);
//! a track unseen for more than `window` steps is closed, and one that comes
//! back within the window keeps its id. A step is one frame of the run (one
//! annotated frame for WILDTRACK: 0.5 s).
//!
//! A constant-velocity nearest-neighbour tracker, deliberately simple: on the
//! ground plane people are far apart compared with the error of their fused
//! positions, which is what makes the multi-view association worth having.

use crate::{assign_with_unmatched, AffinityMatrix};
use serde::{Deserialize, Serialize};

/// How tracks are continued.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackerOptions {
    /// Gate around a track's predicted position, world units.
    pub gate: f64,
    /// How far a person may walk per step beyond the gate, world units.
    pub speed: f64,
    /// Steps a track may go unseen and still be continued.
    pub window: usize,
}

impl TrackerOptions {
    /// The defaults in centimetres, scaled to a dataset's world unit:
    /// gate 75 cm, 100 cm per step (a brisk walk at WILDTRACK's 0.5 s per annotated
    /// frame is 70-90 cm), window 10 steps (5 s at WILDTRACK's rate).
    pub fn for_units(units_per_cm: f64) -> Self {
        Self { gate: 75.0 * units_per_cm, speed: 100.0 * units_per_cm, window: 10 }
    }
}

/// The share of a track's velocity its prediction uses. People turn: on the
/// synthetic scenes (seeds 0-2, 12 frames, 20 people) full constant-velocity
/// prediction gave 89-100 % IDF1 (55, 36, 2 ID switches), the last position
/// alone 97-100 % (22, 8, 2), half the velocity 96-100 % (23, 1, 2).
pub const VELOCITY_DAMPING: f64 = 0.5;

/// Steps a track must be seen in before its claims count in full.
pub const CONFIRMED_HITS: usize = 5;

/// Per step a track goes unseen beyond the first, its claims count this much less.
pub const MISSED_STEP_DECAY: f64 = 0.7;

/// How much a track's claim on a person counts against its rivals' claims,
/// in (0, 1]: `min(hits, CONFIRMED_HITS) / CONFIRMED_HITS` times
/// `MISSED_STEP_DECAY^(gap − 1)`, as a track's probability of being a person
/// still there. A track seen once may be a split person's fragment or a false
/// alarm; a track unseen for a few steps has a gate grown by `speed · gap`, and
/// with equal claims it took people from their own track of the step before
/// at a comparable share of its gate. The factor scales the gain, not the
/// gate, so a track without a rival is continued as before. Measured with
/// detector boxes (`geometric`, 20 frames, 25 people; BENCHMARKS "The tracker's
/// claims"): chosen on seeds 3-5 (IDF1 with full-body detections 69-76 → 85-88 %),
/// then checked on seeds 6-8 (64-80 → 80-91 %); annotation boxes unchanged.
fn claim(hits: usize, gap: usize) -> f64 {
    let confirmed = hits.clamp(1, CONFIRMED_HITS) as f64 / CONFIRMED_HITS as f64;
    confirmed * MISSED_STEP_DECAY.powi(gap.saturating_sub(1) as i32)
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Track {
    id: u64,
    pos: [f64; 2],
    vel: [f64; 2],
    last: usize,
    hits: usize,
}

/// Gives ids to each frame's persons so that the same person keeps one.
///
/// Online: a step sees only its own frame and the tracks of the frames before.
/// Its whole state serialises (the live service checkpoints it), so a tracker
/// read back continues exactly as the one written would have.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTracker {
    options: TrackerOptions,
    tracks: Vec<Track>,
    next_id: u64,
    step: usize,
}

impl GroundTracker {
    /// A tracker with no track; ids start at 1.
    pub fn new(options: TrackerOptions) -> Self {
        Self { options, tracks: Vec::new(), next_id: 1, step: 0 }
    }

    /// The ids of the next frame's persons, given their ground positions
    /// (`None`: no position, e.g. every foot above the horizon: such a person
    /// gets an id of its own that no later frame continues).
    pub fn step(&mut self, positions: &[Option<[f64; 2]>]) -> Vec<u64> {
        let t = self.step;
        self.step += 1;
        let o = self.options;
        self.tracks.retain(|tr| t - tr.last <= o.window);
        // Predicted positions: the damped velocity extrapolated over at most 3
        // steps (a longer gap is better served by the last position and a wide
        // gate).
        let pred: Vec<([f64; 2], f64)> = self
            .tracks
            .iter()
            .map(|tr| {
                let gap = (t - tr.last) as f64;
                let k = VELOCITY_DAMPING * gap.min(3.0);
                ([tr.pos[0] + tr.vel[0] * k, tr.pos[1] + tr.vel[1] * k], o.gate + o.speed * gap)
            })
            .collect();
        let gain = AffinityMatrix::from_fn(self.tracks.len(), positions.len(), |i, j| match positions[j] {
            Some(p) => {
                let (q, g) = pred[i];
                let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
                let inside = 1.0 - d2 / (g * g);
                if inside <= 0.0 {
                    return -1.0;
                }
                let tr = &self.tracks[i];
                // A track seen more often wins a tie (the older identity).
                inside * claim(tr.hits, t - tr.last) + 1e-6 * (tr.hits.min(100) as f64)
            }
            None => -1.0,
        });
        let zeros_t = vec![0.0; self.tracks.len()];
        let zeros_p = vec![0.0; positions.len()];
        let pairs = assign_with_unmatched(&gain, &zeros_t, &zeros_p).expect("finite gains");
        let mut ids = vec![0u64; positions.len()];
        let mut taken = vec![false; positions.len()];
        for a in pairs {
            let p = positions[a.j].expect("only positioned persons have a positive gain");
            let tr = &mut self.tracks[a.i];
            let gap = (t - tr.last) as f64;
            let v = [(p[0] - tr.pos[0]) / gap, (p[1] - tr.pos[1]) / gap];
            // Exponential smoothing of the velocity (half new, half old):
            // fused positions jitter by tens of centimetres.
            tr.vel = if tr.hits > 1 { [0.5 * (tr.vel[0] + v[0]), 0.5 * (tr.vel[1] + v[1])] } else { v };
            tr.pos = p;
            tr.last = t;
            tr.hits += 1;
            ids[a.j] = tr.id;
            taken[a.j] = true;
        }
        for (j, p) in positions.iter().enumerate() {
            if taken[j] {
                continue;
            }
            let id = self.next_id;
            self.next_id += 1;
            ids[j] = id;
            if let Some(p) = p {
                self.tracks.push(Track { id, pos: *p, vel: [0.0, 0.0], last: t, hits: 1 });
            }
        }
        ids
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scripted_walk_keeps_ids_through_an_occlusion_gap() {
        // Two people walk towards each other along y = 0 and y = 150 (cm), 80 cm
        // per step; person B is hidden (not associated) at steps 4-6; a third
        // person appears at step 8; A leaves for good after step 9.
        let mut tr = GroundTracker::new(TrackerOptions::for_units(1.0));
        let mut seen_a = Vec::new();
        let mut seen_b = Vec::new();
        let mut seen_c = Vec::new();
        for t in 0..14 {
            let a = [80.0 * t as f64, 0.0];
            let b = [1200.0 - 80.0 * t as f64, 150.0];
            let c = [500.0, 900.0 + 10.0 * t as f64];
            let mut obs = Vec::new();
            let mut who = Vec::new();
            if t <= 9 {
                obs.push(Some(a));
                who.push('a');
            }
            if !(4..=6).contains(&t) {
                obs.push(Some(b));
                who.push('b');
            }
            if t >= 8 {
                obs.push(Some(c));
                who.push('c');
            }
            let ids = tr.step(&obs);
            for (w, id) in who.iter().zip(ids) {
                match w {
                    'a' => seen_a.push(id),
                    'b' => seen_b.push(id),
                    _ => seen_c.push(id),
                }
            }
        }
        assert!(seen_a.iter().all(|&i| i == 1), "{seen_a:?}");
        assert!(seen_b.iter().all(|&i| i == 2), "{seen_b:?}");
        assert!(seen_c.iter().all(|&i| i == 3), "{seen_c:?}");
    }

    #[test]
    fn a_person_keeps_its_track_against_a_fragment_seen_once_nearby() {
        let mut tr = GroundTracker::new(TrackerOptions::for_units(1.0));
        // Person A stands at the origin for steps 0-4 (track 1); at step 3 a
        // fragment of a split association appears 120 cm away (track 2), then
        // is gone.
        for t in 0..5 {
            let mut obs = vec![Some([0.0, 0.0])];
            if t == 3 {
                obs.push(Some([120.0, 0.0]));
            }
            let ids = tr.step(&obs);
            assert_eq!(ids[0], 1, "step {t}");
        }
        // Step 5: A steps 100 cm towards where the fragment was. The fragment's
        // track is 20 cm away inside a gate grown for its gap (a share 0.005 of
        // its gate against A's 0.33), but it was seen once and two steps ago, so
        // A's own track keeps A.
        assert_eq!(tr.step(&[Some([100.0, 0.0])]), vec![1]);
        // Without a rival the fragment's track is still continued (the claim
        // scales the gain, not the gate).
        let mut solo = GroundTracker::new(TrackerOptions::for_units(1.0));
        assert_eq!(solo.step(&[Some([120.0, 0.0])]), vec![1]);
        assert_eq!(solo.step(&[]), Vec::<u64>::new());
        assert_eq!(solo.step(&[Some([140.0, 0.0])]), vec![1]);
        assert!((claim(1, 2) - 0.2 * 0.7).abs() < 1e-12 && claim(7, 1) == 1.0);
    }

    #[test]
    fn a_return_after_the_window_gets_a_new_id_and_far_jumps_are_not_continued() {
        let o = TrackerOptions { gate: 50.0, speed: 50.0, window: 2 };
        let mut tr = GroundTracker::new(o);
        assert_eq!(tr.step(&[Some([0.0, 0.0])]), vec![1]);
        // Gone 3 steps (> window): a new id on return.
        for _ in 0..3 {
            assert!(tr.step(&[]).is_empty());
        }
        assert_eq!(tr.step(&[Some([10.0, 0.0])]), vec![2]);
        // Jumps 1000 units in one step: a new person, not the same one.
        assert_eq!(tr.step(&[Some([1010.0, 0.0])]), vec![3]);
        // No position: an id of its own.
        assert_eq!(tr.step(&[None]), vec![4]);
    }
}
