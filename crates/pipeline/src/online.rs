//! The all-camera association online (docs/METHOD.md §10): one frame at a
//! time, each answer from that frame and the frames before it, never a later
//! one. The live service (`mvassoc serve`) and `mvassoc associate --online`
//! both drive this one engine, so a replayed dataset gets the same identities
//! either way.
//!
//! Per frame: each overlapping pair present scores its box pairs with the
//! robust ground model under the pair's current ground transfer
//! ([`robust_edges`], the batch graph's edges); the boxes are
//! clustered across the cameras ([`cluster`]); each group's ground position is
//! fused ([`crate::frame_graph::fused_ground`], after [`crate::frame_graph::attach_fragments`]) and the ground tracker continues
//! the ids ([`GroundTracker`], already online).
//!
//! **Refinement online.** Batch refines each pair's ground homography from all
//! frames at once; online it is re-estimated, by the same
//! [`refine::refine`], from the frames seen so far: first after
//! [`RefitSchedule::bootstrap`] frames, then each time the count doubles, then
//! every [`RefitSchedule::max_interval`] frames. A refit runs on a thread of
//! its own beside the association and takes effect exactly
//! [`RefitSchedule::delay`] frames after it started (a refit due while one is
//! under way is skipped), so no frame waits for it and the answers do not
//! depend on the machine's speed. The frames it learns from are
//! an evenly spaced sample of everything seen, at most
//! [`RefitSchedule::history`] of them (when full, every other one is dropped
//! and the spacing doubles), so memory stays flat however long the stream.
//! Until the first refit a pair uses the calibration's homography.
//!
//! The whole state ([`OnlineState`]) serialises: the live service checkpoints
//! it and a restarted service continues exactly where the old one stopped.

use crate::frame_graph::robust_edges;
use crate::method::GroundSettings;
use anyhow::{Context, Result};
use mvassoc_assoc::global_tracking::{GroundTracker, TrackerOptions};
use mvassoc_assoc::ground::{self, Feet, GroundTransfer};
use mvassoc_assoc::multiview::{cluster, Graph};
use mvassoc_assoc::bayes::BoxedMatches;
use mvassoc_assoc::refine::{self, FrameFeet};
use mvassoc_assoc::tracklets::{window_masses, Tracklets, DEFAULT_MIN_IOU};
use crate::method::{logistic_slope_weighted, EVIDENCE_BOUND};
use mvassoc_datasets::identities::{GlobalPerson, IdentityFrame};
use mvassoc_datasets::CameraIndex;
use mvassoc_geometry::{plane_homography, Camera, Homography, PixelBox};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// When each pair's geometry is re-estimated, and from how many frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RefitSchedule {
    /// Frames before the first refinement (the bootstrap).
    pub bootstrap: u64,
    /// At most this many frames are kept to learn from (an evenly spaced
    /// sample of all frames seen).
    pub history: usize,
    /// Once the count of frames seen has doubled up to this interval, the
    /// geometry is re-estimated every this many frames.
    pub max_interval: u64,
    /// A refit started after frame `n` is used from frame `n + delay` on: it
    /// runs beside the association meanwhile, so no frame waits for it
    /// (unless it is not done by then), and the frame it takes effect at is
    /// fixed, so every run gets the same answers whatever the machine's speed.
    pub delay: u64,
}

impl Default for RefitSchedule {
    /// 5 frames (2.5 s at WILDTRACK's rate) before the first estimate; 60
    /// frames to learn from, as many as batch refinement's search uses
    /// (`RefineOptions::search_frames`); then every 1,000 frames (8 min at
    /// WILDTRACK's rate: a rig's geometry does not drift faster). Each refit
    /// takes effect 25 frames after it starts: a refit of 21 pairs from 60
    /// frames takes about 1.5 s on 2 cores (measured: with 10 frames, one
    /// frame in 400 waited 1.7 s for it at 10 frames/s).
    fn default() -> Self {
        Self { bootstrap: 5, history: 60, max_interval: 1000, delay: 25 }
    }
}

impl RefitSchedule {
    /// Whether the geometry is re-estimated after the `seen`-th frame (1-based):
    /// at `b`, `2b`, `4b`, ... while the step is below the interval `m`, then
    /// every `m` frames.
    pub fn refits_at(&self, seen: u64) -> bool {
        let (b, m) = (self.bootstrap.max(1), self.max_interval.max(1));
        // The end of the doubling phase: the first b·2^k at or past m.
        let mut end = b;
        while end < m {
            if end == seen {
                return true;
            }
            end *= 2;
        }
        seen >= end && (seen - end).is_multiple_of(m)
    }
}

/// How the batch command runs online (`associate --online`): the schedule of
/// the refits and the ground settings the engine refines with (the prepared
/// pairs need no batch refinement then).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OnlineSettings {
    /// When the geometry is re-estimated.
    pub schedule: RefitSchedule,
    /// The robust ground model and whether (and how) each pair is refined.
    pub ground: GroundSettings,
}

/// What the online association takes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OnlineOptions {
    /// The robust ground model and whether (and how) each pair is refined.
    pub ground: GroundSettings,
    /// How identities are carried over time.
    pub tracker: TrackerOptions,
    /// Whether each pair's scores respect the pair's own one-to-one answer.
    pub pair_exclusivity: bool,
    /// When the geometry is re-estimated.
    pub schedule: RefitSchedule,
}

/// What `fused` adds online (docs/METHOD.md §10.1): M5's evidence over the
/// frames t-K..t only (batch's window is t-K..t+K), weighted by a logistic
/// fit of the evidence of every frame seen so far.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FusedOptions {
    /// Confidence threshold θ of a correspondence.
    pub theta: f64,
    /// σ of the distance weighting, working pixels.
    pub sigma: f64,
    /// α of the Bayesian affinity.
    pub alpha: f64,
    /// K: frames before the current one that M5 counts.
    pub window: usize,
}

/// One pair's evidence for one frame: both views' boxes at working
/// resolution (linked into tracklets over the window) and the frame's
/// correspondences reduced to them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairEvidence {
    /// View a's boxes, working resolution, in the frame's box order.
    pub boxes_a: Vec<PixelBox>,
    /// View b's.
    pub boxes_b: Vec<PixelBox>,
    /// The correspondences reduced to the boxes.
    pub matches: BoxedMatches,
}

/// Bins of the evidence samples over [-EVIDENCE_BOUND, EVIDENCE_BOUND].
const EVIDENCE_BINS: usize = 161;

impl PairEvidence {
    /// A pair's evidence from its frame's correspondences (`corrs`, working
    /// resolution, as the matching stage or a worker gives them) and both
    /// views' boxes at working resolution: the reduction of
    /// [`crate::method::PreparedPair::new`].
    pub fn of(g: &crate::pair::PairGeometry, boxes_a: Vec<PixelBox>, boxes_b: Vec<PixelBox>, corrs: &[mvassoc_correspondence::Correspondence]) -> Self {
        let matches = BoxedMatches::for_cameras(corrs, &boxes_a, &boxes_b, &g.h_ab, &g.cam_a, &g.cam_b);
        Self { boxes_a, boxes_b, matches }
    }

    /// Evidence without correspondences (a view that sent no image).
    pub fn empty(boxes_a: Vec<PixelBox>, boxes_b: Vec<PixelBox>) -> Self {
        let matches = BoxedMatches { n_a: boxes_a.len(), n_b: boxes_b.len(), ..Default::default() };
        Self { boxes_a, boxes_b, matches }
    }
}

/// One pair's fused state: the window and the binned samples of the fit.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct FusedPair {
    window: std::collections::VecDeque<PairEvidence>,
    positive: Vec<f64>,
    negative: Vec<f64>,
}

/// One frame's answer.
#[derive(Clone, Debug)]
pub struct OnlineFrame {
    /// The frame's persons, as `identities.json` holds a frame.
    pub identity: IdentityFrame,
    /// Per camera of the rig (0-based order), the global id of each of its boxes
    /// (empty for a camera without boxes or absent).
    pub ids: Vec<Vec<u64>>,
    /// Per pair of the associator (its order), the pair's own one-to-one
    /// answer (pairs of box indices); empty where a camera is absent.
    pub pairwise: Vec<Vec<(usize, usize)>>,
}

/// A pair's geometry as it stands.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct PairState {
    a: usize,
    b: usize,
    /// The current ground homography a → b (row-major), oriented.
    h_ab: [f64; 9],
    /// Whether `h_ab` was estimated (false: the calibration's, orientation
    /// still chosen per frame from the frames seen).
    refined: bool,
    /// Scale of the model's deviations the last refinement measured.
    uncertainty_scale: f64,
}

/// One remembered frame: each camera's boxes (`None`: the camera was absent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct HistoryFrame {
    boxes: Vec<Option<Vec<[f64; 4]>>>,
}

/// Everything the online association carries from frame to frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OnlineState {
    /// Frames stepped so far.
    pub seen: u64,
    pairs: Vec<PairState>,
    history: Vec<HistoryFrame>,
    /// Every `spacing`-th frame joins the history.
    spacing: u64,
    tracker: GroundTracker,
    /// A refit under way: the frame count it takes effect at, and the frames
    /// it learns from (the history when it started).
    pending: Option<(u64, Vec<HistoryFrame>)>,
}

impl OnlineState {
    /// Frames kept to learn the geometry from (at most the schedule's `history`).
    pub fn history_len(&self) -> usize {
        self.history.len()
    }
}

/// What `fused` carries from frame to frame besides [`OnlineState`]: each
/// pair's window of evidence and the binned samples of its weight's fit. It
/// holds correspondences (up to a megabyte or two for a 7-camera rig), so
/// the live service stores it beside the checkpoint rather than in it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FusedState {
    pairs: Vec<FusedPair>,
}

/// Each pair's refined homography and the uncertainty scale it measured.
type Refits = Vec<(Homography, f64)>;

/// The online association of one rig.
pub struct OnlineAssociator {
    cameras: Vec<Camera>,
    /// The calibration's ground homography of each pair (a → b).
    initial: Vec<Homography>,
    opts: OnlineOptions,
    state: OnlineState,
    /// The thread computing `state.pending`'s refit.
    refitting: Option<std::thread::JoinHandle<Refits>>,
    /// With `fused`: its options and each pair's window and samples
    /// (checkpointed apart from [`OnlineState`]: [`Self::fused_state`]).
    fused: Option<(FusedOptions, Vec<FusedPair>)>,
}

fn to_box(b: &[f64; 4]) -> PixelBox {
    PixelBox { xmin: b[0], ymin: b[1], xmax: b[2], ymax: b[3] }
}

impl OnlineAssociator {
    /// An associator over `cameras` (the rig's, native resolution, 0-based
    /// order) taking evidence from `pairs`.
    pub fn new(cameras: Vec<Camera>, pairs: &[(CameraIndex, CameraIndex)], opts: OnlineOptions) -> Result<Self> {
        let mut initial = Vec::with_capacity(pairs.len());
        let mut states = Vec::with_capacity(pairs.len());
        for &(a, b) in pairs {
            anyhow::ensure!(a.0 < cameras.len() && b.0 < cameras.len() && a != b, "pair ({a},{b}) is not a pair of the rig's {} cameras", cameras.len());
            let h = plane_homography(&cameras[a.0], &cameras[b.0], 0.0).with_context(|| format!("pair ({a},{b}): the ground plane homography"))?;
            initial.push(h);
            states.push(PairState { a: a.0, b: b.0, h_ab: h.row_major(), refined: false, uncertainty_scale: 1.0 });
        }
        let state = OnlineState { seen: 0, pairs: states, history: Vec::new(), spacing: 1, tracker: GroundTracker::new(opts.tracker), pending: None };
        Ok(Self { cameras, initial, opts, state, refitting: None, fused: None })
    }

    /// The same associator running `fused`: each step then takes every
    /// present pair's [`PairEvidence`] ([`Self::step_with`]).
    pub fn with_fused(mut self, options: FusedOptions) -> Self {
        let pairs = vec![FusedPair { positive: vec![0.0; EVIDENCE_BINS], negative: vec![0.0; EVIDENCE_BINS], ..Default::default() }; self.state.pairs.len()];
        self.fused = Some((options, pairs));
        self
    }

    /// The state to checkpoint.
    pub fn state(&self) -> &OnlineState {
        &self.state
    }

    /// Continues from a checkpointed state (of an associator with the same
    /// cameras, pairs and options).
    pub fn restore(&mut self, state: OnlineState) -> Result<()> {
        let same_pairs = state.pairs.len() == self.state.pairs.len()
            && state.pairs.iter().zip(&self.state.pairs).all(|(x, y)| (x.a, x.b) == (y.a, y.b));
        anyhow::ensure!(same_pairs, "the checkpoint's camera pairs differ from this rig's");
        anyhow::ensure!(
            state.history.iter().all(|h| h.boxes.len() == self.cameras.len()),
            "the checkpoint's frames have another number of cameras than this rig's {}",
            self.cameras.len()
        );
        self.state = state;
        // A refit under way when the state was written starts again from its frames.
        self.refitting = self.state.pending.as_ref().map(|(_, frames)| self.spawn_refit(frames.clone()));
        Ok(())
    }

    /// `fused`'s state to checkpoint (`None`: the associator runs `geometric`).
    pub fn fused_state(&self) -> Option<FusedState> {
        self.fused.as_ref().map(|(_, p)| FusedState { pairs: p.clone() })
    }

    /// Continues `fused` from a checkpointed [`FusedState`] (with the
    /// [`OnlineState`] of the same moment, [`Self::restore`]).
    pub fn restore_fused(&mut self, state: FusedState) -> Result<()> {
        let (_, pairs) = self.fused.as_mut().context("the associator does not run fused")?;
        anyhow::ensure!(state.pairs.len() == pairs.len(), "the checkpoint's fused state has {} pairs, this rig {}", state.pairs.len(), pairs.len());
        anyhow::ensure!(
            state.pairs.iter().all(|p| p.positive.len() == EVIDENCE_BINS && p.negative.len() == EVIDENCE_BINS),
            "the checkpoint's fused state has another binning"
        );
        *pairs = state.pairs;
        Ok(())
    }

    /// The camera pairs (0-based), in the associator's order.
    pub fn pairs(&self) -> Vec<(CameraIndex, CameraIndex)> {
        self.state.pairs.iter().map(|p| (CameraIndex(p.a), CameraIndex(p.b))).collect()
    }

    /// Associates the next frame. `boxes`: per camera of the rig, its boxes in
    /// native pixels, `None` when the camera sent nothing for this frame.
    pub fn step(&mut self, frame: u32, boxes: &[Option<Vec<PixelBox>>]) -> Result<OnlineFrame> {
        self.step_with(frame, boxes, None)
    }

    /// [`Self::step`] with, for `fused`, each pair's evidence (in the
    /// associator's pair order; `None` where a camera of the pair is absent).
    pub fn step_with(&mut self, frame: u32, boxes: &[Option<Vec<PixelBox>>], evidence: Option<Vec<Option<PairEvidence>>>) -> Result<OnlineFrame> {
        self.step_seen(frame, boxes, evidence, None)
    }

    /// [`Self::step_with`] with each box's colours (per camera of the rig,
    /// per box; [`crate::appearance::colours`] of the frame's images), which
    /// the tracker compares as the batch association does (docs/METHOD.md
    /// §9.2); `None`, or a camera without colours: the tracker goes by
    /// position there.
    pub fn step_seen(
        &mut self,
        frame: u32,
        boxes: &[Option<Vec<PixelBox>>],
        evidence: Option<Vec<Option<PairEvidence>>>,
        colours: Option<&crate::appearance::FrameColours>,
    ) -> Result<OnlineFrame> {
        anyhow::ensure!(boxes.len() == self.cameras.len(), "frame {frame}: {} cameras given, the rig has {}", boxes.len(), self.cameras.len());
        if let Some(c) = colours {
            anyhow::ensure!(
                c.len() == boxes.len() && c.iter().zip(boxes).all(|(c, b)| c.is_empty() || c.len() == b.as_ref().map_or(0, Vec::len)),
                "frame {frame}: the colours do not follow the boxes (one list per camera, one entry per box)"
            );
        }
        self.remember(boxes);
        if self.state.pending.as_ref().is_some_and(|p| p.0 == self.state.seen) {
            self.apply_refit();
        }
        // A refit is due and none is under way (in the doubling phase one may
        // still be: that one is skipped, the same way on every run).
        if self.opts.ground.refine && self.opts.schedule.refits_at(self.state.seen) && self.state.pending.is_none() {
            let frames = self.state.history.clone();
            self.refitting = Some(self.spawn_refit(frames.clone()));
            self.state.pending = Some((self.state.seen + self.opts.schedule.delay, frames));
            if self.opts.schedule.delay == 0 {
                self.apply_refit();
            }
        }
        let model = self.opts.ground.model;
        let feet: Vec<Option<Feet>> =
            boxes.iter().zip(&self.cameras).map(|(b, cam)| b.as_ref().map(|b| Feet::seen_by(cam, b))).collect();
        // Nodes: every box of every present camera, camera by camera.
        let mut offsets = vec![0usize];
        let mut nodes = Vec::new();
        for (k, b) in boxes.iter().enumerate() {
            let n = b.as_ref().map_or(0, Vec::len);
            nodes.extend((0..n).map(|i| (k, i)));
            offsets.push(nodes.len());
        }
        let mut g = Graph::new(nodes.iter().map(|n| n.0).collect());
        let mut pairwise = Vec::with_capacity(self.state.pairs.len());
        let mut evidence = evidence.unwrap_or_default();
        for (k, p) in self.state.pairs.iter().enumerate() {
            let (Some(fa), Some(fb)) = (&feet[p.a], &feet[p.b]) else {
                pairwise.push(Vec::new());
                if let Some((_, fp)) = &mut self.fused {
                    // The pair's tracklets break where a camera is absent.
                    fp[k].window.clear();
                }
                continue;
            };
            let gt = self.transfer(p, fa);
            let m = model.scaled(p.uncertainty_scale);
            let mut s = ground::scores(fa.len(), fb.len(), &gt.d2_matrix(fa, fb, &m), m.gate);
            if let Some((o, fp)) = &mut self.fused {
                let ev = evidence.get_mut(k).and_then(Option::take).with_context(|| format!("frame {frame}: fused needs the evidence of pair ({},{})", p.a + 1, p.b + 1))?;
                anyhow::ensure!(
                    ev.boxes_a.len() == fa.len() && ev.boxes_b.len() == fb.len(),
                    "frame {frame}: pair ({},{})'s evidence has other boxes than the frame",
                    p.a + 1,
                    p.b + 1
                );
                fused_scores(o, &mut fp[k], ev, &gt, fa, fb, &m, &mut s);
            }
            let (edges, alone) = robust_edges(s, m.gate, self.opts.pair_exclusivity);
            for i in 0..edges.rows() {
                for j in 0..edges.cols() {
                    g.add_edge(offsets[p.a] + i, offsets[p.b] + j, edges.get(i, j));
                }
            }
            pairwise.push(alone);
        }
        let labels = cluster(&g);
        let groups = labels.iter().copied().max().map_or(0, |m| m + 1);
        let mut members: Vec<Vec<(usize, usize)>> = vec![Vec::new(); groups];
        for (u, &l) in labels.iter().enumerate() {
            members[l].push(nodes[u]);
        }
        let view_box = |k: usize, i: usize| -> &PixelBox { &boxes[k].as_ref().expect("a node's camera is present")[i] };
        let positions = crate::frame_graph::ground_groups(&mut members, |k| &self.cameras[k], view_box, &model);
        // Colours are per camera of the rig: camera k is the rig's k-th.
        let rig: Vec<CameraIndex> = (0..self.cameras.len()).map(CameraIndex).collect();
        let track_ids = self.state.tracker.step_observed(&crate::associate::observations(&members, &positions, colours.map(|c| (c, rig.as_slice()))));
        let mut ids: Vec<Vec<u64>> = boxes.iter().map(|b| vec![0; b.as_ref().map_or(0, Vec::len)]).collect();
        let mut people = Vec::with_capacity(members.len());
        for (l, m) in members.iter().enumerate() {
            let mut bx = BTreeMap::new();
            for &(k, i) in m {
                ids[k][i] = track_ids[l];
                let b = view_box(k, i);
                bx.insert((k + 1).to_string(), [b.xmin, b.ymin, b.xmax, b.ymax]);
            }
            people.push(GlobalPerson { id: track_ids[l], ground: positions[l], boxes: bx });
        }
        people.sort_by_key(|p| p.id);
        Ok(OnlineFrame { identity: IdentityFrame { frame, people }, ids, pairwise })
    }

    /// The pair's ground transfer now: the refined one, or the calibration's
    /// oriented by the feet of view a seen so far (as batch orients it by all
    /// its frames' feet).
    fn transfer(&self, p: &PairState, current: &Feet) -> GroundTransfer {
        let h = Homography::from_row_major(p.h_ab);
        if p.refined {
            if let Some(gt) = GroundTransfer::new(h, &[]) {
                return gt;
            }
        }
        let mut hint: Vec<_> = current.points.clone();
        for f in &self.state.history {
            if let (Some(a), Some(_)) = (&f.boxes[p.a], &f.boxes[p.b]) {
                hint.extend(a.iter().map(|b| to_box(b).bottom_centre()));
            }
        }
        GroundTransfer::new(h, &hint).expect("the calibration's ground homography is invertible (checked when built)")
    }

    /// Adds the frame to the evenly spaced history (dropping every other one
    /// and doubling the spacing when it is full).
    fn remember(&mut self, boxes: &[Option<Vec<PixelBox>>]) {
        let s = &mut self.state;
        let index = s.seen;
        s.seen += 1;
        if !index.is_multiple_of(s.spacing) {
            return;
        }
        s.history.push(HistoryFrame {
            boxes: boxes.iter().map(|b| b.as_ref().map(|b| b.iter().map(|x| [x.xmin, x.ymin, x.xmax, x.ymax]).collect())).collect(),
        });
        if s.history.len() > self.opts.schedule.history.max(2) {
            // Keep the frames whose index is a multiple of the doubled spacing:
            // the history's entries are the frames 0, s, 2s, ... in order.
            let kept: Vec<HistoryFrame> = std::mem::take(&mut s.history).into_iter().step_by(2).collect();
            s.history = kept;
            s.spacing *= 2;
        }
    }

    /// Starts re-estimating every pair's geometry from `frames` on a thread of
    /// its own (the pairs in parallel; each pair's refinement is
    /// deterministic, so the result is the same on any number of threads).
    fn spawn_refit(&self, frames: Vec<HistoryFrame>) -> std::thread::JoinHandle<Refits> {
        let cameras = self.cameras.clone();
        let initial = self.initial.clone();
        let pairs: Vec<(usize, usize)> = self.state.pairs.iter().map(|p| (p.a, p.b)).collect();
        let (model, options) = (self.opts.ground.model, self.opts.ground.options);
        std::thread::spawn(move || {
            pairs
                .par_iter()
                .zip(&initial)
                .map(|(&(a, b), h0)| {
                    let feet: Vec<FrameFeet> = frames
                        .iter()
                        .filter_map(|f| match (&f.boxes[a], &f.boxes[b]) {
                            (Some(ba), Some(bb)) => Some(FrameFeet {
                                a: Feet::seen_by(&cameras[a], &ba.iter().map(to_box).collect::<Vec<_>>()),
                                b: Feet::seen_by(&cameras[b], &bb.iter().map(to_box).collect::<Vec<_>>()),
                            }),
                            _ => None,
                        })
                        .collect();
                    let r = refine::refine(h0, &feet, &model, &options);
                    (r.transfer.h_ab, r.uncertainty_scale)
                })
                .collect()
        })
    }

    /// Takes the refit under way into use (waiting for it if it is not done).
    fn apply_refit(&mut self) {
        let handle = self.refitting.take().expect("a pending refit has its thread");
        let refits = handle.join().expect("the refinement does not panic");
        for (p, (h, scale)) in self.state.pairs.iter_mut().zip(refits) {
            p.h_ab = h.row_major();
            p.refined = true;
            p.uncertainty_scale = scale;
        }
        self.state.pending = None;
    }
}

/// The bin of an evidence value.
fn evidence_bin(x: f64) -> usize {
    let t = (x + EVIDENCE_BOUND) / (2.0 * EVIDENCE_BOUND) * (EVIDENCE_BINS - 1) as f64;
    (t.round().max(0.0) as usize).min(EVIDENCE_BINS - 1)
}

/// A bin's centre.
fn bin_centre(k: usize) -> f64 {
    -EVIDENCE_BOUND + 2.0 * EVIDENCE_BOUND * k as f64 / (EVIDENCE_BINS - 1) as f64
}

/// Adds `fused`'s evidence to a pair's scores `s` for the current frame: the
/// frame joins the window, M5's masses are counted over the window (tracklets
/// linked within it), the frame's samples join the fit (the geometric
/// association's confident pairs against their rivals, as batch's
/// `PreparedPair::evidence_weight` takes them), and the weight fitted to all
/// samples so far (bounded to [0, 1], as batch's) scales the evidence.
#[allow(clippy::too_many_arguments)]
fn fused_scores(o: &FusedOptions, fp: &mut FusedPair, ev: PairEvidence, gt: &GroundTransfer, fa: &Feet, fb: &Feet, m: &mvassoc_assoc::ground::GroundModel, s: &mut mvassoc_assoc::AffinityMatrix) {
    fp.window.push_back(ev);
    while fp.window.len() > o.window + 1 {
        fp.window.pop_front();
    }
    let t = fp.window.len() - 1;
    let matches: Vec<BoxedMatches> = fp.window.iter().map(|w| w.matches.clone()).collect();
    let tracks_a = Tracklets::link(&fp.window.iter().map(|w| w.boxes_a.clone()).collect::<Vec<_>>(), DEFAULT_MIN_IOU);
    let tracks_b = Tracklets::link(&fp.window.iter().map(|w| w.boxes_b.clone()).collect::<Vec<_>>(), DEFAULT_MIN_IOU);
    let masses = window_masses(&matches, &tracks_a, &tracks_b, t, o.window, o.theta, o.sigma);
    let a = masses.bayes_affinity(o.alpha);
    let k = ((masses.n_a + 1) * (masses.n_b + 1)) as f64;
    let evidence: Vec<f64> = a.as_slice().iter().map(|v| (v * k).ln().clamp(-EVIDENCE_BOUND, EVIDENCE_BOUND)).collect();
    let nb = fb.len();
    let frame = FrameFeet { a: fa.clone(), b: fb.clone() };
    for (i, j) in refine::associate(gt, &frame, m, None) {
        if gt.terms(fa, i, fb, j, m).0 >= 1.0 {
            continue;
        }
        fp.positive[evidence_bin(evidence[i * nb + j])] += 1.0;
        for jj in (0..nb).filter(|&jj| jj != j) {
            fp.negative[evidence_bin(evidence[i * nb + jj])] += 1.0;
        }
        for ii in (0..fa.len()).filter(|&ii| ii != i) {
            fp.negative[evidence_bin(evidence[ii * nb + j])] += 1.0;
        }
    }
    let xs: Vec<f64> = (0..EVIDENCE_BINS).flat_map(|b| [bin_centre(b), bin_centre(b)]).collect();
    let ys: Vec<f64> = (0..EVIDENCE_BINS).flat_map(|_| [1.0, 0.0]).collect();
    let counts: Vec<f64> = (0..EVIDENCE_BINS).flat_map(|b| [fp.positive[b], fp.negative[b]]).collect();
    let lambda = logistic_slope_weighted(&xs, &ys, |k| counts[k]).clamp(0.0, 1.0);
    if lambda > 0.0 {
        *s = mvassoc_assoc::AffinityMatrix::from_fn(s.rows(), s.cols(), |i, j| s.get(i, j) + lambda * evidence[i * nb + j]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mvassoc_datasets::{Dataset, FrameAnnotations};

    fn mini() -> (Dataset, Vec<FrameAnnotations>) {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-mini");
        let ds = Dataset::open(&root, None).unwrap();
        let frames = ds.frames.iter().map(|&f| ds.annotations(f).unwrap()).collect();
        (ds, frames)
    }

    fn engine(ds: &Dataset, schedule: RefitSchedule) -> OnlineAssociator {
        let cams: Vec<CameraIndex> = (0..ds.num_cameras()).map(CameraIndex).collect();
        let pairs = crate::associate::overlapping_pairs(ds, &cams);
        let opts = OnlineOptions {
            ground: GroundSettings::default(),
            tracker: TrackerOptions::for_units(ds.description.units_per_cm),
            pair_exclusivity: true,
            schedule,
        };
        OnlineAssociator::new(ds.cameras.clone(), &pairs, opts).unwrap()
    }

    fn boxes(ds: &Dataset, ann: &FrameAnnotations) -> Vec<Option<Vec<PixelBox>>> {
        (0..ds.num_cameras()).map(|c| Some(ann.boxes_in(CameraIndex(c)).into_iter().map(|(_, b)| b).collect())).collect()
    }

    #[test]
    fn a_checkpointed_state_continues_exactly_and_the_history_stays_bounded() {
        let (ds, frames) = mini();
        // A small history and interval, so that thinning and late refits happen within 40 frames.
        let schedule = RefitSchedule { bootstrap: 3, history: 8, max_interval: 8, delay: 3 };
        let mut whole = engine(&ds, schedule);
        let mut first = engine(&ds, schedule);
        for ann in &frames[..21] {
            let a = whole.step(ann.frame.0, &boxes(&ds, ann)).unwrap();
            let b = first.step(ann.frame.0, &boxes(&ds, ann)).unwrap();
            assert_eq!(a.identity, b.identity);
        }
        assert!(first.state().pending.is_some(), "the checkpoint is taken with a refit under way");
        let text = serde_json::to_string(first.state()).unwrap();
        drop(first);
        let mut resumed = engine(&ds, schedule);
        resumed.restore(serde_json::from_str(&text).unwrap()).unwrap();
        for ann in &frames[21..] {
            let a = whole.step(ann.frame.0, &boxes(&ds, ann)).unwrap();
            let b = resumed.step(ann.frame.0, &boxes(&ds, ann)).unwrap();
            assert_eq!(a.identity, b.identity, "frame {}", ann.frame.0);
            assert!(whole.state().history_len() <= 8);
        }
        assert_eq!(whole.state(), resumed.state());
        // Every input box is in exactly one person, and the annotation boxes are associated.
        let f = whole.step(frames[0].frame.0, &boxes(&ds, &frames[0])).unwrap();
        let n: usize = f.identity.people.iter().map(|p| p.boxes.len()).sum();
        assert_eq!(n, (0..7).map(|c| frames[0].boxes_in(CameraIndex(c)).len()).sum::<usize>());
    }

    /// Each box's colours from its annotated person (distinct per person).
    fn colours_of(ds: &Dataset, ann: &FrameAnnotations, scramble: bool) -> crate::appearance::FrameColours {
        (0..ds.num_cameras())
            .map(|c| {
                ann.boxes_in(CameraIndex(c))
                    .into_iter()
                    .map(|(k, _)| {
                        let id = ann.persons[k].person_id as usize + if scramble { 7 } else { 0 };
                        let n = mvassoc_assoc::appearance::BINS;
                        crate::appearance::Colours::from_bins([&[(id * 7) % n], &[(id * 11 + 3) % n], &[(id * 5 + 1) % n]])
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn colours_are_used_online_without_looking_ahead_and_survive_a_checkpoint() {
        let (ds, frames) = mini();
        let run = |scramble_at: Option<usize>, checkpoint_at: Option<usize>| {
            let mut e = engine(&ds, RefitSchedule::default());
            let mut out = Vec::new();
            for (t, ann) in frames[..12].iter().enumerate() {
                if checkpoint_at == Some(t) {
                    let text = serde_json::to_string(e.state()).unwrap();
                    e = engine(&ds, RefitSchedule::default());
                    e.restore(serde_json::from_str(&text).unwrap()).unwrap();
                }
                let c = colours_of(&ds, ann, scramble_at == Some(t));
                out.push(e.step_seen(ann.frame.0, &boxes(&ds, ann), None, Some(&c)).unwrap().identity);
            }
            out
        };
        let plain = run(None, None);
        let scrambled = run(Some(10), None);
        assert_eq!(plain[..10], scrambled[..10], "frame 10's colours changed an earlier frame's ids");
        assert_eq!(plain, run(None, Some(5)), "the tracks' colours are part of the checkpoint");
        // Colours that tell nobody apart change nothing against none at all.
        let mut with = engine(&ds, RefitSchedule::default());
        let mut without = engine(&ds, RefitSchedule::default());
        for ann in &frames[..12] {
            let same: crate::appearance::FrameColours =
                (0..ds.num_cameras()).map(|c| vec![Some(crate::appearance::Colours::flat([90, 90, 90])); ann.boxes_in(CameraIndex(c)).len()]).collect();
            let b = boxes(&ds, ann);
            assert_eq!(with.step_seen(ann.frame.0, &b, None, Some(&same)).unwrap().identity, without.step(ann.frame.0, &b).unwrap().identity);
        }
        // Colours that do not follow the boxes are refused.
        let mut e = engine(&ds, RefitSchedule::default());
        let short: crate::appearance::FrameColours = vec![vec![None]; ds.num_cameras()];
        let err = e.step_seen(frames[0].frame.0, &boxes(&ds, &frames[0]), None, Some(&short)).unwrap_err().to_string();
        assert!(err.contains("colours do not follow the boxes"), "{err}");
    }

    #[test]
    fn a_frame_is_answered_without_looking_ahead_and_an_absent_camera_gives_no_box() {
        let (ds, frames) = mini();
        let run = |tamper: bool| {
            let mut e = engine(&ds, RefitSchedule::default());
            let mut out = Vec::new();
            for (t, ann) in frames[..12].iter().enumerate() {
                let mut b = boxes(&ds, ann);
                if tamper && t == 10 {
                    // Frame 10 changes: camera 3 absent, camera 1's boxes shifted.
                    b[2] = None;
                    for x in b[0].as_mut().unwrap() {
                        x.xmin += 40.0;
                        x.xmax += 40.0;
                    }
                }
                out.push(e.step(ann.frame.0, &b).unwrap());
            }
            out
        };
        let (plain, tampered) = (run(false), run(true));
        for t in 0..10 {
            assert_eq!(plain[t].identity, tampered[t].identity, "frame index {t} saw a later frame");
        }
        assert!(tampered[10].identity.people.iter().all(|p| !p.boxes.contains_key("3")));
        assert!(tampered[10].ids[2].is_empty());
    }

    #[test]
    fn fused_without_correspondences_is_geometric_and_needs_its_evidence() {
        let (ds, frames) = mini();
        let mut geometric = engine(&ds, RefitSchedule::default());
        let fo = FusedOptions { theta: 0.0, sigma: 10.0, alpha: 1.0, window: 2 };
        let mut fused = engine(&ds, RefitSchedule::default()).with_fused(fo);
        let pairs = fused.pairs();
        for ann in &frames[..8] {
            let b = boxes(&ds, ann);
            // No correspondence: M5's affinity is uniform, the evidence 0, its weight 0.
            let evidence = pairs
                .iter()
                .map(|&(a, c)| {
                    let (ba, bb) = (b[a.0].clone().unwrap(), b[c.0].clone().unwrap());
                    let matches = BoxedMatches { n_a: ba.len(), n_b: bb.len(), ..Default::default() };
                    Some(PairEvidence { boxes_a: ba, boxes_b: bb, matches })
                })
                .collect();
            assert_eq!(geometric.step(ann.frame.0, &b).unwrap().identity, fused.step_with(ann.frame.0, &b, Some(evidence)).unwrap().identity);
        }
        let e = fused.step(frames[8].frame.0, &boxes(&ds, &frames[8])).unwrap_err().to_string();
        assert!(e.contains("fused needs the evidence of pair"), "{e}");
    }

    #[test]
    fn fused_state_round_trips_and_a_resumed_engine_continues_exactly() {
        let (ds, frames) = mini();
        let fo = FusedOptions { theta: 0.0, sigma: 10.0, alpha: 1.0, window: 2 };
        let make = || engine(&ds, RefitSchedule::default()).with_fused(fo);
        // Made-up correspondences: a few between equal-indexed boxes, a few
        // between the neighbours, varied with the frame.
        let evidence = |t: usize, b: &[Option<Vec<PixelBox>>], pairs: &[(CameraIndex, CameraIndex)]| -> Vec<Option<PairEvidence>> {
            pairs
                .iter()
                .map(|&(a, c)| {
                    let (ba, bb) = (b[a.0].clone().unwrap(), b[c.0].clone().unwrap());
                    let mut m = BoxedMatches { n_a: ba.len(), n_b: bb.len(), ..Default::default() };
                    for i in 0..ba.len().min(bb.len()) {
                        for k in 0..(1 + (i + t) % 4) {
                            let j = if k == 3 { (i + 1) % bb.len() } else { i };
                            m.box_a.push(i as u16);
                            m.box_b.push(j as u16);
                            m.confidence.push(0.5 + 0.1 * k as f32);
                            m.dist2.push((k * k) as f32 * 20.0);
                        }
                    }
                    Some(PairEvidence { boxes_a: ba, boxes_b: bb, matches: m })
                })
                .collect()
        };
        let (mut whole, mut first) = (make(), make());
        let pairs = whole.pairs();
        for (t, ann) in frames[..6].iter().enumerate() {
            let b = boxes(&ds, ann);
            let x = whole.step_with(ann.frame.0, &b, Some(evidence(t, &b, &pairs))).unwrap();
            assert_eq!(x.identity, first.step_with(ann.frame.0, &b, Some(evidence(t, &b, &pairs))).unwrap().identity);
        }
        let state = serde_json::to_string(first.state()).unwrap();
        let fused = serde_json::to_string(&first.fused_state().unwrap()).unwrap();
        let (mut resumed, mut forgetful) = (make(), make());
        for e in [&mut resumed, &mut forgetful] {
            e.restore(serde_json::from_str(&state).unwrap()).unwrap();
        }
        resumed.restore_fused(serde_json::from_str(&fused).unwrap()).unwrap();
        for (t, ann) in frames[6..12].iter().enumerate() {
            let b = boxes(&ds, ann);
            let ev = evidence(t + 6, &b, &pairs);
            let x = whole.step_with(ann.frame.0, &b, Some(ev.clone())).unwrap();
            assert_eq!(x.identity, resumed.step_with(ann.frame.0, &b, Some(ev.clone())).unwrap().identity, "frame {}", ann.frame.0);
            forgetful.step_with(ann.frame.0, &b, Some(ev)).unwrap();
        }
        assert_eq!(whole.fused_state(), resumed.fused_state());
        assert_ne!(whole.fused_state(), forgetful.fused_state(), "without its fused state an engine forgets the samples");
        // A fused state of another rig is refused.
        let mut geometric = engine(&ds, RefitSchedule::default());
        assert!(geometric.restore_fused(whole.fused_state().unwrap()).unwrap_err().to_string().contains("does not run fused"));
    }

    #[test]
    fn binned_samples_fit_the_weight_the_samples_fit() {
        // Samples at bin centres, with repeats: the weighted fit of the bins
        // equals the plain fit of the samples.
        let (mut xs, mut ys) = (Vec::new(), Vec::new());
        let mut bins = vec![(0.0f64, 0.0f64); EVIDENCE_BINS];
        for k in 0..600usize {
            let b = (k * 37) % EVIDENCE_BINS;
            let y = if (k % 3 == 0) == (bin_centre(b) > -1.0) { 1.0 } else { 0.0 };
            xs.push(bin_centre(b));
            ys.push(y);
            if y > 0.5 { bins[b].0 += 1.0 } else { bins[b].1 += 1.0 }
        }
        let plain = crate::method::logistic_slope(&xs, &ys);
        let bx: Vec<f64> = (0..EVIDENCE_BINS).flat_map(|b| [bin_centre(b), bin_centre(b)]).collect();
        let by: Vec<f64> = (0..EVIDENCE_BINS).flat_map(|_| [1.0, 0.0]).collect();
        let bw: Vec<f64> = bins.iter().flat_map(|&(p, n)| [p, n]).collect();
        let binned = logistic_slope_weighted(&bx, &by, |k| bw[k]);
        assert!(plain != 0.0 && (plain - binned).abs() < 1e-9, "{plain} vs {binned}");
        assert_eq!(evidence_bin(-EVIDENCE_BOUND), 0);
        assert_eq!(evidence_bin(EVIDENCE_BOUND), EVIDENCE_BINS - 1);
        assert_eq!(evidence_bin(0.0), EVIDENCE_BINS / 2);
    }

    #[test]
    fn the_schedule_doubles_then_keeps_an_interval() {
        let s = RefitSchedule { bootstrap: 5, history: 60, max_interval: 200, delay: 0 };
        let at: Vec<u64> = (1..=1000).filter(|&n| s.refits_at(n)).collect();
        assert_eq!(at, vec![5, 10, 20, 40, 80, 160, 320, 520, 720, 920]);
        let t = RefitSchedule { bootstrap: 1, history: 4, max_interval: 4, delay: 0 };
        let at: Vec<u64> = (1..=20).filter(|&n| t.refits_at(n)).collect();
        assert_eq!(at, vec![1, 2, 4, 8, 12, 16, 20]);
    }
}
