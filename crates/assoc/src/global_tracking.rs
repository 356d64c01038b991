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
use crate::appearance::Colours;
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

/// How much a person seen in one view claims a track last continued with a
/// person seen in two views or more. A single view's person is a false alarm,
/// a fragment of a split association or a person only one camera sees now;
/// its position is that view's alone, metres off along the viewing ray for a
/// far person. At full claim such a person, nearer by chance to a track's
/// prediction, took the track from the person the other views confirmed, who
/// then got a new id (the most common id change with detector boxes). Half:
/// a confirmed person within the gate wins, while a person whose own track it
/// is, now seen in one view, still keeps it against a rival that is farther
/// (a strict order, confirmed persons first as ByteTrack takes its confident
/// detections first, swapped two people whose views alternated; annotation
/// boxes then lost 1 point of IDF1 on two seeds of six).
pub const SINGLE_VIEW_CLAIM: f64 = 0.5;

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
    /// The views of the person it was last continued with (0: not known,
    /// a checkpoint of an older version).
    #[serde(default)]
    views: usize,
    /// Per view (0-based camera position), the person's colours there,
    /// smoothed over the steps it was continued in that view.
    #[serde(default)]
    colours: std::collections::BTreeMap<usize, Colours>,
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
    /// gets an id of its own that no later frame continues). Each person
    /// counts as seen in one view: [`Self::step_observed`] with the views.
    pub fn step(&mut self, positions: &[Option<[f64; 2]>]) -> Vec<u64> {
        let obs: Vec<Observation> = positions.iter().map(|&pos| Observation { pos, views: 1, colours: Vec::new() }).collect();
        self.step_observed(&obs)
    }

    /// The ids of the next frame's persons (docs/METHOD.md §9.2), each with
    /// the views it was associated across: a person seen in one view claims
    /// a track last continued with several views at [`SINGLE_VIEW_CLAIM`].
    pub fn step_observed(&mut self, obs: &[Observation]) -> Vec<u64> {
        let t = self.step;
        self.step += 1;
        let o = self.options;
        self.tracks.retain(|tr| t - tr.last <= o.window);
        let mut ids = vec![0u64; obs.len()];
        let mut taken = vec![false; obs.len()];
        let rows: Vec<usize> = (0..self.tracks.len()).collect();
        let cols: Vec<usize> = (0..obs.len()).collect();
        for (i, j) in self.matches(t, &rows, &cols, obs) {
            let p = obs[j].pos.expect("only positioned persons have a positive gain");
            let tr = &mut self.tracks[i];
            let gap = (t - tr.last) as f64;
            let v = [(p[0] - tr.pos[0]) / gap, (p[1] - tr.pos[1]) / gap];
            // Exponential smoothing of the velocity (half new, half old):
            // fused positions jitter by tens of centimetres.
            tr.vel = if tr.hits > 1 { [0.5 * (tr.vel[0] + v[0]), 0.5 * (tr.vel[1] + v[1])] } else { v };
            tr.pos = p;
            tr.last = t;
            tr.hits += 1;
            tr.views = obs[j].views;
            for (v, c) in &obs[j].colours {
                tr.colours.entry(*v).or_insert(*c).blend(c, APPEARANCE_UPDATE);
            }
            ids[j] = tr.id;
            taken[j] = true;
        }
        for (j, ob) in obs.iter().enumerate() {
            if taken[j] {
                continue;
            }
            let id = self.next_id;
            self.next_id += 1;
            ids[j] = id;
            if let Some(p) = ob.pos {
                self.tracks.push(Track { id, pos: p, vel: [0.0, 0.0], last: t, hits: 1, views: ob.views, colours: ob.colours.iter().copied().collect() });
            }
        }
        ids
    }

    /// The one-to-one matches (track, person) of step `t` among the tracks
    /// `rows` and the persons `cols` that maximise the summed gain.
    fn matches(&self, t: usize, rows: &[usize], cols: &[usize], obs: &[Observation]) -> Vec<(usize, usize)> {
        let o = self.options;
        // Predicted positions: the damped velocity extrapolated over at most 3
        // steps (a longer gap is better served by the last position and a wide
        // gate).
        let pred: Vec<([f64; 2], f64)> = rows
            .iter()
            .map(|&i| {
                let tr = &self.tracks[i];
                let gap = (t - tr.last) as f64;
                let k = VELOCITY_DAMPING * gap.min(3.0);
                ([tr.pos[0] + tr.vel[0] * k, tr.pos[1] + tr.vel[1] * k], o.gate + o.speed * gap)
            })
            .collect();
        let gain = AffinityMatrix::from_fn(rows.len(), cols.len(), |r, c| match obs[cols[c]].pos {
            Some(p) => {
                let (q, g) = pred[r];
                let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
                let inside = 1.0 - d2 / (g * g);
                if inside <= 0.0 {
                    return -1.0;
                }
                let tr = &self.tracks[rows[r]];
                // One view's person against a track several views confirmed.
                let support = if obs[cols[c]].views < 2 && tr.views >= 2 { SINGLE_VIEW_CLAIM } else { 1.0 };
                let looks = appearance_factor(&tr.colours, &obs[cols[c]].colours);
                // A track seen more often wins a tie (the older identity).
                inside * claim(tr.hits, t - tr.last) * support * looks + 1e-6 * (tr.hits.min(100) as f64)
            }
            None => -1.0,
        });
        let pairs = assign_with_unmatched(&gain, &vec![0.0; rows.len()], &vec![0.0; cols.len()]).expect("finite gains");
        pairs.into_iter().map(|a| (rows[a.i], cols[a.j])).collect()
    }
}

/// The least an appearance that does not match leaves of a gain.
///
/// A track and a person are compared by their boxes' colours in the views
/// both were seen in ([`Colours`]): the gain is scaled by `floor + (1 − floor)
/// σ((m − d) / w)` of the mean distance `d`, the posterior that they are the
/// same person when the two are a priori equally likely: on full-body
/// detector boxes of two scenes (seeds 3 and 4), a box's distance to its own
/// person's track in that view is 0.25 at the median, to a neighbour's 0.45;
/// the log-likelihood ratio of the two falls about linearly in `d`, through 0
/// at [`APPEARANCE_MIDPOINT`], by 1 every [`APPEARANCE_WIDTH`]
/// (BENCHMARKS "A stronger appearance"). The floor is there because a box
/// partly hidden shows its occluder's colours.
pub const APPEARANCE_FLOOR: f64 = 0.6;

/// The distance at which a track and a person are as likely the same as not.
pub const APPEARANCE_MIDPOINT: f64 = 0.315;

/// The distance over which their odds change by a factor e.
pub const APPEARANCE_WIDTH: f64 = 0.06;

/// How much of a person's colours a track takes on at each step it is continued in a view.
pub const APPEARANCE_UPDATE: f32 = 0.5;

/// How alike a track and a person look in the views both were seen in
/// ([`APPEARANCE_FLOOR`]); 1 without a common view.
fn appearance_factor(track: &std::collections::BTreeMap<usize, Colours>, person: &[(usize, Colours)]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0;
    for (v, c) in person {
        if let Some(t) = track.get(v) {
            sum += t.distance(c);
            n += 1;
        }
    }
    if n == 0 {
        return 1.0;
    }
    let d = sum / n as f64;
    APPEARANCE_FLOOR + (1.0 - APPEARANCE_FLOOR) / (1.0 + ((d - APPEARANCE_MIDPOINT) / APPEARANCE_WIDTH).exp())
}

/// One person of a frame for the tracker.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// Ground position (`None`: none could be computed).
    pub pos: Option<[f64; 2]>,
    /// The views the person was associated across (its boxes).
    pub views: usize,
    /// Its colours in each view where they could be read (0-based camera position).
    pub colours: Vec<(usize, Colours)>,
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

    #[test]
    fn a_false_alarm_in_one_view_for_three_steps_does_not_take_a_confirmed_track() {
        // A walks 80 cm per step, seen in 3 views; at steps 4-6 its fused
        // position is 100 cm off the track's prediction (a far view's foot
        // jitter) while one view's false alarm sits on the prediction. At full
        // claim the false alarm would take A's track (gain 1.0 against 0.67).
        let mut tr = GroundTracker::new(TrackerOptions::for_units(1.0));
        for t in 0..10 {
            let x = 80.0 * t as f64;
            let jitter = (4..=6).contains(&t);
            let a = Observation { pos: Some([if jitter { x + 60.0 } else { x }, 0.0]), views: 3, colours: Vec::new() };
            let mut obs = vec![a];
            if jitter {
                obs.push(Observation { pos: Some([x - 40.0, 0.0]), views: 1, colours: Vec::new() });
            }
            let ids = tr.step_observed(&obs);
            assert_eq!(ids[0], 1, "step {t}: A keeps its id");
            if jitter {
                assert_ne!(ids[1], 1, "step {t}: the false alarm");
            }
        }
        // A person seen in one view keeps its own single-view track against a
        // confirmed newcomer that is farther (views alternate near the rim of
        // the cameras' coverage).
        let mut tr = GroundTracker::new(TrackerOptions::for_units(1.0));
        let p = |x: f64, views: usize| Observation { pos: Some([x, 0.0]), views, colours: Vec::new() };
        assert_eq!(tr.step_observed(&[p(0.0, 1), p(300.0, 2)]), vec![1, 2]);
        assert_eq!(tr.step_observed(&[p(250.0, 1), p(50.0, 2)]), vec![2, 1], "nearest tracks, whatever the views");
        assert!((SINGLE_VIEW_CLAIM - 0.5).abs() < 1e-12);
    }

    #[test]
    fn colours_keep_two_people_apart_when_their_positions_swap() {
        // A walks along y = 0, B along y = 60 cm, both 80 cm per step; at
        // step 3 the ground positions, far views' and noisy, put each nearer
        // the other's lane. By position alone the tracks swap people; A's
        // torso and legs are red in view 0, B's blue.
        let red = Colours::flat([200, 20, 20]);
        let blue = Colours::flat([20, 30, 200]);
        let run = |looks: bool| -> Vec<Vec<u64>> {
            let mut tr = GroundTracker::new(TrackerOptions::for_units(1.0));
            let mut out = Vec::new();
            for t in 0..6 {
                let x = 80.0 * t as f64;
                let (a, b) = if t == 3 { ([x + 40.0, 55.0], [x - 40.0, 5.0]) } else { ([x, 0.0], [x, 60.0]) };
                let c = |v: Colours| if looks { vec![(0, v)] } else { Vec::new() };
                out.push(tr.step_observed(&[Observation { pos: Some(a), views: 2, colours: c(red) }, Observation { pos: Some(b), views: 2, colours: c(blue) }]));
            }
            out
        };
        assert!(run(true).iter().all(|ids| ids == &vec![1, 2]), "{:?}", run(true));
        assert_eq!(run(false)[3], vec![2, 1], "without colours the positions swap them (the case this guards)");
        // No common view: no factor; equal colours: full gain.
        assert_eq!(appearance_factor(&Default::default(), &[(0, red)]), 1.0);
        assert!(appearance_factor(&[(0, red)].into_iter().collect(), &[(0, red)]) > 0.99);
        let far = appearance_factor(&[(0, red)].into_iter().collect(), &[(0, blue), (3, red)]);
        assert!((far - APPEARANCE_FLOOR).abs() < 0.01, "{far}");
    }

    #[test]
    fn a_person_who_leaves_for_eight_frames_comes_back_with_the_same_id() {
        // A stands at x = 0 for 3 steps, is unseen for 8 (behind a pillar, or
        // out of every view), and comes back 3 m away, still within the window
        // (10) and the gate grown for the gap (75 + 9 x 100 cm). B, 12 m off,
        // walks throughout and keeps its own id; C appears 20 m away meanwhile
        // and gets a new one.
        let mut tr = GroundTracker::new(TrackerOptions::for_units(1.0));
        let p = |x: f64, y: f64| Observation { pos: Some([x, y]), views: 3, colours: Vec::new() };
        for t in 0..3 {
            assert_eq!(tr.step_observed(&[p(0.0, 0.0), p(1200.0, 50.0 * t as f64)]), vec![1, 2]);
        }
        for t in 3..11 {
            let mut obs = vec![p(1200.0, 50.0 * t as f64)];
            if t == 6 {
                obs.push(p(2000.0, 2000.0));
            }
            let ids = tr.step_observed(&obs);
            assert_eq!(ids[0], 2, "step {t}: B");
            if t == 6 {
                assert_eq!(ids[1], 3, "C is new");
            }
        }
        assert_eq!(tr.step_observed(&[p(300.0, 0.0), p(1200.0, 550.0)]), vec![1, 2], "A back after 8 unseen steps");
    }

    #[test]
    fn two_people_crossing_keep_their_ids_while_one_is_missed_in_two_views() {
        // A walks along y = 0 towards +x, B along y = 120 cm towards -x, 80 cm
        // per step; they pass at step 5. At steps 4-6 B is missed in two of its
        // three views: its position is the remaining view's alone, pulled 70 cm
        // towards A's lane along that view's ray.
        let mut tr = GroundTracker::new(TrackerOptions::for_units(1.0));
        for t in 0..10 {
            let (xa, xb) = (80.0 * t as f64, 800.0 - 80.0 * t as f64);
            let missed = (4..=6).contains(&t);
            let b = Observation { pos: Some([xb, if missed { 50.0 } else { 120.0 }]), views: if missed { 1 } else { 3 }, colours: Vec::new() };
            let a = Observation { pos: Some([xa, 0.0]), views: 3, colours: Vec::new() };
            assert_eq!(tr.step_observed(&[a, b]), vec![1, 2], "step {t}");
        }
    }

    #[test]
    fn a_person_cut_by_the_image_border_keeps_its_id() {
        // A walks along y = 0 (80 cm per step) out of view 1 through its left
        // border; B walks beside it, 150 cm away. While A's box in view 1 is
        // cut (steps 3-5) its bottom centre moves inward by half the lost
        // width, so view 1 puts A's feet 40, 60, 80 cm off towards B's lane and
        // the fused position of the two views is half that off; from step 6 A
        // is out of view 1 and seen by view 2 alone (its own, unbiased
        // position), a single-view person whose claim is halved against B's.
        let mut tr = GroundTracker::new(TrackerOptions::for_units(1.0));
        for t in 0..10 {
            let x = 80.0 * t as f64;
            let (ya, views) = match t {
                3..=5 => (0.5 * (40.0 + 20.0 * (t - 3) as f64), 2),
                6.. => (0.0, 1),
                _ => (0.0, 2),
            };
            let a = Observation { pos: Some([x, ya]), views, colours: Vec::new() };
            let b = Observation { pos: Some([x + 30.0, 150.0]), views: 3, colours: Vec::new() };
            assert_eq!(tr.step_observed(&[b, a]), vec![1, 2], "step {t}");
        }
    }
}
