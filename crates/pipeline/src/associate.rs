//! All cameras at once (docs/METHOD.md §9): from the prepared pairs of every
//! overlapping camera pair to one identity per person across the views of a
//! frame (constrained correlation clustering of the pairwise scores), carried
//! over time by a ground-plane tracker, with the metrics of §9.3 for the
//! result and for the independent pairwise baseline beside it.
//!
//! Data flow: [`crate::run::prepare`] (pairs, boxes, correspondences) ->
//! per frame and pair the method's scores -> [`mvassoc_assoc::multiview`]
//! -> fused ground positions -> [`mvassoc_assoc::global_tracking`] ->
//! [`Identities`] and [`AssociationMetrics`].

use crate::method::{Config, Method, PreparedPair};
use crate::frame_graph::{clustering_edges, robust_edges, FLOOR_IN_MAX_SCORES};
use crate::online::{OnlineAssociator, OnlineOptions, OnlineSettings};
use crate::run::Prepared;
use anyhow::Result;
use mvassoc_assoc::detection::DetectionScores;
use mvassoc_assoc::counts::{Counts, Scores};
use mvassoc_assoc::eval::{end_to_end_bound, CameraPair};
use mvassoc_assoc::global_eval::{identity_scores, ipaa_sample, pair_counts, pairs_from_ids, pairs_of_equal_ids, IdentityScores, Ipaa, TrackFrame};
use mvassoc_assoc::global_tracking::{GroundTracker, Observation, TrackerOptions};
use mvassoc_assoc::ground::GroundModel;
use mvassoc_assoc::multiview::{cluster, cycle_inconsistent, Graph};
use mvassoc_datasets::identities::{GlobalPerson, IdentityFrame, Identities};
use mvassoc_datasets::{CameraIndex, Dataset, FrameAnnotations};
use mvassoc_geometry::{Camera, PixelBox};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, HashSet};

/// What the all-camera association takes beyond the prepared pairs.
#[derive(Clone, Copy, Debug)]
pub struct AssociateOptions {
    /// The pairwise method whose scores are combined.
    pub method: Method,
    /// Its parameters.
    pub cfg: Config,
    /// How identities are carried over time.
    pub tracker: TrackerOptions,
    /// Whether each pair's scores respect the pair's own one-to-one answer
    /// (docs/METHOD.md §9.1; [`respect_pair_answer`](mvassoc_assoc::multiview::respect_pair_answer)). On by default.
    pub pair_exclusivity: bool,
    /// Online (docs/METHOD.md §10): each frame from itself and the frames
    /// before, with the geometry refined as frames accumulate, by the engine
    /// the live service runs ([`crate::online`]); `None`: batch.
    pub online: Option<OnlineSettings>,
}


/// One frame's answers: the multi-view group of every box, and each pair's
/// own assignment (pairs of box indices), in the run's pair order.
type Solved = (Vec<usize>, Vec<Vec<(usize, usize)>>);

/// One frame's boxes across the cameras, as the clustering sees them.
#[derive(Clone, Debug)]
pub struct FrameBoxes {
    /// Per node: (position in the run's camera list, index in that camera's boxes).
    pub nodes: Vec<(usize, usize)>,
    /// First node of each camera (prefix offsets, one more than cameras).
    pub offsets: Vec<usize>,
}

impl FrameBoxes {
    fn new(ann: &FrameAnnotations, cameras: &[CameraIndex]) -> Self {
        let mut nodes = Vec::new();
        let mut offsets = vec![0];
        for (k, &c) in cameras.iter().enumerate() {
            let n = ann.boxes_in(c).len();
            nodes.extend((0..n).map(|i| (k, i)));
            offsets.push(nodes.len());
        }
        Self { nodes, offsets }
    }
}

/// The result of [`associate`].
#[derive(Clone, Debug)]
pub struct Association {
    /// The identities, as `identities.json` holds them.
    pub identities: Identities,
    /// Per frame, per camera position, the global id of each box (the order
    /// of the frame's boxes in that camera).
    pub ids: Vec<Vec<Vec<u64>>>,
    /// The metrics of docs/METHOD.md §9.3.
    pub metrics: AssociationMetrics,
}

/// Counts and scores of one method over the pairs and frames.
#[derive(Clone, Debug, Serialize)]
pub struct MethodMetrics {
    /// Pooled pairwise scores (association-only with detections: false
    /// negatives over the persons detected in both views).
    pub pooled: Scores,
    /// With detections: the pooled end-to-end scores.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pooled_end_to_end: Option<Scores>,
    /// Per camera pair.
    pub per_pair: Vec<PairMetrics>,
    /// IPAA-100/90/80 over (frame, pair) samples.
    pub ipaa: Ipaa,
    /// (frame, camera triplet) samples whose three pairwise answers contradict
    /// each other around the cycle.
    pub inconsistent_triplets: u64,
    /// (frame, camera triplet) samples checked.
    pub triplets: u64,
}

/// One camera pair's scores.
#[derive(Clone, Debug, Serialize)]
pub struct PairMetrics {
    /// The pair (1-based in JSON).
    pub pair: CameraPair,
    /// Pooled over the frames.
    #[serde(flatten)]
    pub scores: Scores,
}

/// What `metrics.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct AssociationMetrics {
    /// The pairwise method combined.
    pub method: Method,
    /// Frames associated.
    pub frames: usize,
    /// The camera pairs that contributed (1-based).
    pub pairs: Vec<CameraPair>,
    /// The multi-view result.
    pub multiview: MethodMetrics,
    /// Each pair solved alone by the same method (the paper's setting).
    pub pairwise: MethodMetrics,
    /// IDF1 and ID switches of the global identities per camera.
    pub identity: Vec<IdentityScores>,
    /// IDF1 pooled over the cameras (identity counts summed, then divided).
    pub idf1: f64,
    /// ID switches summed over the cameras.
    pub id_switches: u64,
    /// Whether the tracker had the boxes' colours (`--no-appearance` or no frames: not).
    #[serde(default)]
    pub appearance: bool,
    /// ID switches per 100 annotated boxes (a person in a view in a frame),
    /// all cameras together.
    #[serde(default)]
    pub id_switches_per_100: f64,
    /// Fragmentation: the global ids a person's boxes carried over the run
    /// (boxes matched to the person, all views), mean over the annotated
    /// persons that were matched at all (1 is perfect).
    #[serde(default)]
    pub ids_per_person: f64,
    /// The ids seen in one view only in every frame ([`Identities::single_view_ids`]).
    #[serde(default)]
    pub single_view_ids: usize,
    /// With detections: the detector against the annotations per camera
    /// (§5.2's matching), the bound of each camera's IDF1 (an id can only be
    /// right on a matched box).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detector: Option<Vec<DetectionScores>>,
    /// With detections: the same pooled over the cameras.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detector_pooled: Option<Scores>,
    /// With detections: the highest pooled end-to-end F1 any association could
    /// reach with these detections (every person detected in both views of a
    /// pair paired, nothing else; `PairResult::end_to_end_bound`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub end_to_end_bound: Option<f64>,
    /// With simulated detections that give their sources (`sources/`): the
    /// scores of a correct association, which pairs exactly the boxes drawn
    /// round one simulated person, under the same §5.2 scoring.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub correct_association: Option<CorrectAssociation>,
    /// How far the fused ground positions are from the annotated ones
    /// (`positionID`), when the annotations give positions.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ground_error: Option<GroundError>,
    /// The tracker's settings.
    pub tracker: TrackerOptions,
    /// Whether the pairs' scores respected each pair's own answer
    /// (`--no-pair-exclusivity` turns it off).
    pub pair_exclusivity: bool,
}

/// What a correct association of simulated detections scores: every pair of
/// boxes drawn round the same simulated person paired, nothing else. Under
/// §5.2 a box that misses its person's annotated box (IoU < 0.5) is
/// background, so such a pair is an FP although it is right; the association
/// F1 a method can reach while pairing what is true is this one.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CorrectAssociation {
    /// Association-only, pooled over pairs and frames.
    pub pooled: Scores,
    /// End-to-end, pooled.
    pub pooled_end_to_end: Option<Scores>,
}

/// The distance between each group's fused ground position and its person's
/// annotated position, in centimetres, over the groups whose
/// boxes are all of one annotated person (a mixed group has no one true
/// position; with detections, boxes matched to no person are background).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GroundError {
    /// Groups measured.
    pub groups: usize,
    /// Median distance.
    pub median_cm: f64,
    /// 90th percentile (nearest rank).
    pub p90_cm: f64,
    /// Largest distance.
    pub max_cm: f64,
}

impl GroundError {
    fn of(mut d: Vec<f64>) -> Option<Self> {
        if d.is_empty() {
            return None;
        }
        d.sort_by(f64::total_cmp);
        let rank = |q: f64| d[((q * d.len() as f64).ceil() as usize).clamp(1, d.len()) - 1];
        Some(Self { groups: d.len(), median_cm: rank(0.5), p90_cm: rank(0.9), max_cm: d[d.len() - 1] })
    }
}

/// The multi-view association of a prepared run over `cameras` (the run's
/// pairs must be pairs of these cameras; pairs absent from the run give no
/// evidence).
pub fn associate(ds: &Dataset, prepared: &Prepared, cameras: &[CameraIndex], opts: &AssociateOptions) -> Result<Association> {
    let pos: HashMap<CameraIndex, usize> = cameras.iter().enumerate().map(|(k, &c)| (c, k)).collect();
    for p in &prepared.pairs {
        anyhow::ensure!(pos.contains_key(&p.a) && pos.contains_key(&p.b), "pair ({},{}) is not among the cameras associated", p.a.one_based(), p.b.one_based());
    }
    let method = opts.method;
    let frames = &prepared.annotations;
    let (ids, out_frames, pairwise_pairs, ground_errors) = match opts.online {
        None => solve_batch(ds, prepared, cameras, &pos, opts),
        Some(settings) => solve_online(ds, prepared, cameras, opts, settings)?,
    };
    let identities = Identities::new(method.to_string(), cameras.iter().map(|c| c.one_based()).collect(), out_frames);
    let multiview_pairs: Vec<Vec<Vec<(usize, usize)>>> = (0..frames.len())
        .map(|t| prepared.pairs.iter().map(|p| pairs_from_ids(&ids[t][pos[&p.a]], &ids[t][pos[&p.b]])).collect())
        .collect();
    let mut metrics = AssociationMetrics {
        method,
        frames: frames.len(),
        pairs: prepared.pairs.iter().map(|p| CameraPair::new(p.a, p.b)).collect(),
        multiview: method_metrics(&prepared.pairs, &multiview_pairs),
        pairwise: method_metrics(&prepared.pairs, &pairwise_pairs),
        identity: Vec::new(),
        idf1: 0.0,
        id_switches: 0,
        appearance: prepared.colours.is_some(),
        id_switches_per_100: 0.0,
        ids_per_person: 0.0,
        single_view_ids: 0,
        detector: prepared.detector.as_ref().map(|d| cameras.iter().map(|&c| DetectionScores::new(c, frames.len(), d[c.0])).collect()),
        detector_pooled: prepared.detector.as_ref().map(|d| {
            let mut total = Counts::default();
            for &c in cameras {
                total.add(d[c.0]);
            }
            Scores::of(frames.len(), total)
        }),
        end_to_end_bound: None,
        correct_association: prepared.sources.as_ref().map(|src| {
            let answers: Vec<Vec<Vec<(usize, usize)>>> =
                (0..frames.len()).map(|t| prepared.pairs.iter().map(|p| pairs_of_equal_ids(&src[t][p.a.0], &src[t][p.b.0], |s| s >= 0)).collect()).collect();
            let m = method_metrics(&prepared.pairs, &answers);
            CorrectAssociation { pooled: m.pooled, pooled_end_to_end: m.pooled_end_to_end }
        }),
        ground_error: GroundError::of(ground_errors),
        tracker: opts.tracker,
        pair_exclusivity: opts.pair_exclusivity,
    };
    metrics.end_to_end_bound = metrics.multiview.pooled_end_to_end.and_then(|e| end_to_end_bound(&metrics.multiview.pooled, &e));
    let mut a = Association { identities, ids, metrics };
    identity_metrics(prepared, cameras, &mut a);
    Ok(a)
}

/// Per frame the ids of every box (per camera position, per box), the
/// identity frames, each pair's own answers, and the fused positions' errors
/// against the annotated ones (cm).
type Solution = (Vec<Vec<Vec<u64>>>, Vec<IdentityFrame>, Vec<Vec<Vec<(usize, usize)>>>, Vec<f64>);

/// The batch association: every frame clustered from the pairs as prepared
/// (refined from all frames), then tracked.
fn solve_batch(ds: &Dataset, prepared: &Prepared, cameras: &[CameraIndex], pos: &HashMap<CameraIndex, usize>, opts: &AssociateOptions) -> Solution {
    let (method, cfg) = (opts.method, &opts.cfg);
    // Fitted once per pair (the evidence weight of `fused`).
    let lambdas: Vec<Option<f64>> = prepared.pairs.par_iter().map(|p| (method == Method::Fused).then(|| p.evidence_weight(cfg))).collect();
    let frames = &prepared.annotations;
    let layouts: Vec<FrameBoxes> = frames.iter().map(|a| FrameBoxes::new(a, cameras)).collect();
    // Per frame: the groups of the multi-view clustering and each pair's own answer.
    let solved: Vec<Solved> = (0..frames.len())
        .into_par_iter()
        .map(|t| {
            let lay = &layouts[t];
            let mut g = Graph::new(lay.nodes.iter().map(|n| n.0).collect());
            let mut pairwise = Vec::with_capacity(prepared.pairs.len());
            for (p, lambda) in prepared.pairs.iter().zip(&lambdas) {
                let (oa, ob) = (lay.offsets[pos[&p.a]], lay.offsets[pos[&p.b]]);
                let (s, alone) = edge_scores(p, t, method, cfg, *lambda, opts.pair_exclusivity);
                for i in 0..s.rows() {
                    for j in 0..s.cols() {
                        g.add_edge(oa + i, ob + j, s.get(i, j));
                    }
                }
                pairwise.push(alone);
            }
            (cluster(&g), pairwise)
        })
        .collect();
    // Ground positions of the groups, then ids over time.
    let model = prepared.pairs.first().map_or_else(GroundModel::default, |p| p.ground.model);
    let mut tracker = GroundTracker::new(opts.tracker);
    let mut ids: Vec<Vec<Vec<u64>>> = Vec::with_capacity(frames.len());
    let mut out_frames = Vec::with_capacity(frames.len());
    let mut ground_errors = Vec::new();
    for (t, ann) in frames.iter().enumerate() {
        let lay = &layouts[t];
        let labels = &solved[t].0;
        let groups = labels.iter().copied().max().map_or(0, |m| m + 1);
        let in_view: Vec<Vec<(usize, PixelBox)>> = cameras.iter().map(|&c| ann.boxes_in(c)).collect();
        let boxes: Vec<Vec<PixelBox>> = in_view.iter().map(|v| v.iter().map(|&(_, b)| b).collect()).collect();
        let mut members: Vec<Vec<(usize, usize)>> = vec![Vec::new(); groups];
        for (u, &l) in labels.iter().enumerate() {
            members[l].push(lay.nodes[u]);
        }
        let positions = crate::frame_graph::ground_groups(&mut members, |k| &ds.cameras[cameras[k].0], |k, i| &boxes[k][i], &model);
        for (m, x) in members.iter().zip(&positions) {
            let mut persons = m.iter().map(|&(k, i)| &ann.persons[in_view[k][i].0]);
            let Some(first) = persons.next() else { continue };
            if persons.all(|p| p.person_id == first.person_id) {
                if let (Some(x), Some(truth)) = (x, ds.description.position_to_world(first.position_id)) {
                    ground_errors.push((x[0] - truth.x).hypot(x[1] - truth.y) / ds.description.units_per_cm);
                }
            }
        }
        let track_ids = tracker.step_observed(&observations(&members, &positions, prepared.colours.as_ref().map(|c| (&c[t], cameras))));
        let mut frame_ids: Vec<Vec<u64>> = boxes.iter().map(|b| vec![0; b.len()]).collect();
        let mut people = Vec::with_capacity(members.len());
        for (l, m) in members.iter().enumerate() {
            let mut bx = BTreeMap::new();
            for &(k, i) in m {
                frame_ids[k][i] = track_ids[l];
                let b = boxes[k][i];
                bx.insert(cameras[k].one_based().to_string(), [b.xmin, b.ymin, b.xmax, b.ymax]);
            }
            people.push(GlobalPerson { id: track_ids[l], ground: positions[l], boxes: bx });
        }
        people.sort_by_key(|p| p.id);
        out_frames.push(IdentityFrame { frame: ann.frame.0, people });
        ids.push(frame_ids);
    }
    let pairwise_pairs: Vec<Vec<Vec<(usize, usize)>>> = solved.into_iter().map(|s| s.1).collect();
    (ids, out_frames, pairwise_pairs, ground_errors)
}

/// What the tracker sees of a frame's groups: each one's position and views.
/// `colours`: the frame's colours per dataset camera and box, and the
/// cameras associated (a member's `k` is a position among them).
pub(crate) fn observations(
    members: &[Vec<(usize, usize)>],
    positions: &[Option<[f64; 2]>],
    colours: Option<(&crate::appearance::FrameColours, &[CameraIndex])>,
) -> Vec<Observation> {
    members
        .iter()
        .zip(positions)
        .map(|(m, &pos)| Observation {
            pos,
            views: m.len(),
            // A camera whose colours are not known (none given) has an empty list.
            colours: colours.map_or_else(Vec::new, |(c, cams)| {
                m.iter().filter_map(|&(k, i)| c.get(cams[k].0).and_then(|v| v.get(i)).copied().flatten().map(|x| (k, x))).collect()
            }),
        })
        .collect()
}

/// The online association ([`crate::online`]): the frames in order through
/// the engine the live service runs.
fn solve_online(ds: &Dataset, prepared: &Prepared, cameras: &[CameraIndex], opts: &AssociateOptions, settings: OnlineSettings) -> Result<Solution> {
    let fused = opts.method == Method::Fused;
    anyhow::ensure!(
        (opts.method == Method::Geometric || fused) && opts.cfg.ground_kind == crate::method::GroundKind::Robust,
        "--online runs `geometric` (robust ground model) and `fused` (method {} is batch only)",
        opts.method
    );
    let pairs: Vec<(CameraIndex, CameraIndex)> = prepared.pairs.iter().map(|p| (p.a, p.b)).collect();
    let online = OnlineOptions { ground: settings.ground, tracker: opts.tracker, pair_exclusivity: opts.pair_exclusivity, schedule: settings.schedule };
    let mut engine = OnlineAssociator::new(ds.cameras.clone(), &pairs, online)?;
    if fused {
        let c = &opts.cfg;
        engine = engine.with_fused(crate::online::FusedOptions { theta: c.theta, sigma: c.sigma, alpha: c.alpha, window: c.window });
    }
    let n = ds.cameras.len();
    let (mut ids, mut out_frames, mut pairwise, mut ground_errors) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for ann in &prepared.annotations {
        let in_view: Vec<Option<Vec<(usize, PixelBox)>>> = (0..n).map(|c| cameras.contains(&CameraIndex(c)).then(|| ann.boxes_in(CameraIndex(c)))).collect();
        let boxes: Vec<Option<Vec<PixelBox>>> = in_view.iter().map(|v| v.as_ref().map(|v| v.iter().map(|&(_, b)| b).collect())).collect();
        let t = ids.len();
        // fused: each pair's boxes at working resolution and the frame's correspondences, as prepared.
        let evidence = fused.then(|| {
            prepared
                .pairs
                .iter()
                .map(|p| Some(crate::online::PairEvidence { boxes_a: p.frames[t].boxes_a.clone(), boxes_b: p.frames[t].boxes_b.clone(), matches: p.matches[t].clone() }))
                .collect()
        });
        let f = engine.step_seen(ann.frame.0, &boxes, evidence, prepared.colours.as_ref().map(|c| &c[t]))?;
        // The fused positions against the annotated ones, over groups of one person.
        for person in &f.identity.people {
            let mut who = person.boxes.keys().map(|k| {
                let c = k.parse::<usize>().expect("camera keys are numbers") - 1;
                let i = f.ids[c].iter().position(|&id| id == person.id).expect("each box of a person has its id");
                &ann.persons[in_view[c].as_ref().expect("present")[i].0]
            });
            let Some(first) = who.next() else { continue };
            if who.all(|p| p.person_id == first.person_id) {
                if let (Some(x), Some(truth)) = (person.ground, ds.description.position_to_world(first.position_id)) {
                    ground_errors.push((x[0] - truth.x).hypot(x[1] - truth.y) / ds.description.units_per_cm);
                }
            }
        }
        ids.push(cameras.iter().map(|c| f.ids[c.0].clone()).collect());
        pairwise.push(f.pairwise);
        out_frames.push(f.identity);
    }
    Ok((ids, out_frames, pairwise, ground_errors))
}

/// The scores of every box pair of pair `p` at frame `t` for the clustering:
/// the robust methods' log-likelihood ratios (with fused's evidence), the
/// paper's affinities as `ln(A / tau)` (so the gate tau is the break-even
/// point), when `exclusive` capped at 0 where the pair's own answer gives
/// either box to another ([`respect_pair_answer`](mvassoc_assoc::multiview::respect_pair_answer)), then bounded below by the
/// floor of [`FLOOR_IN_MAX_SCORES`]; and that answer (the pairwise baseline),
/// from the same scores.
fn edge_scores(
    p: &PreparedPair,
    t: usize,
    method: Method,
    cfg: &Config,
    lambda: Option<f64>,
    exclusive: bool,
) -> (mvassoc_assoc::AffinityMatrix, Vec<(usize, usize)>) {
    if p.is_robust(method, cfg) {
        let s = p.scores(t, lambda.map(|l| (l, cfg)));
        return robust_edges(s, p.final_model().gate, exclusive);
    }
    let alone = p.associate_with(t, method, cfg, lambda);
    let (a, w) = p.affinity(t, method, cfg);
    let tau = cfg.tau.max(1e-6);
    let floor = -FLOOR_IN_MAX_SCORES * (1.0 / tau).ln();
    let nb = a.cols();
    let s = mvassoc_assoc::AffinityMatrix::from_fn(a.rows(), nb, |i, j| {
        let gated = w.as_ref().is_some_and(|w| w[i * nb + j] <= 0.0);
        if gated {
            floor
        } else {
            (a.get(i, j) / tau).ln()
        }
    });
    (clustering_edges(s, floor, &alone, exclusive), alone)
}

/// Pooled, per-pair, IPAA and cycle metrics of per-frame, per-pair answers.
fn method_metrics(pairs: &[PreparedPair], answers: &[Vec<Vec<(usize, usize)>>]) -> MethodMetrics {
    let mut pooled = Counts::default();
    let mut pooled_e2e = Counts::default();
    let has_e2e = pairs.iter().all(|p| p.end_to_end_positives.is_some()) && !pairs.is_empty();
    let mut per_pair = Vec::with_capacity(pairs.len());
    let mut ipaa = Vec::new();
    for (k, p) in pairs.iter().enumerate() {
        let mut c = Counts::default();
        for (t, pf) in p.frames.iter().enumerate() {
            let x = pair_counts(&pf.ids_a, &pf.ids_b, &answers[t][k]);
            c.add(x);
            if let Some(pos) = &p.end_to_end_positives {
                pooled_e2e.add(Counts { fn_: pos[t].saturating_sub(x.tp), ..x });
            }
            if let Some(s) = ipaa_sample(&pf.ids_a, &pf.ids_b, &answers[t][k]) {
                ipaa.push(s);
            }
        }
        pooled.add(c);
        per_pair.push(PairMetrics { pair: CameraPair::new(p.a, p.b), scores: Scores::of(p.frames.len(), c) });
    }
    let frames = answers.len();
    // Cycle consistency over every camera triplet whose three pairs are in the run.
    let index: HashMap<(CameraIndex, CameraIndex), usize> = pairs.iter().enumerate().map(|(k, p)| ((p.a, p.b), k)).collect();
    let mut cams: Vec<CameraIndex> = pairs.iter().flat_map(|p| [p.a, p.b]).collect();
    cams.sort();
    cams.dedup();
    // Pairs as (a < b) with the answer oriented from the lower camera.
    let oriented = |t: usize, x: CameraIndex, y: CameraIndex| -> Option<Vec<(usize, usize)>> {
        if let Some(&k) = index.get(&(x, y)) {
            Some(answers[t][k].clone())
        } else {
            index.get(&(y, x)).map(|&k| answers[t][k].iter().map(|&(i, j)| (j, i)).collect())
        }
    };
    let (mut triplets, mut inconsistent) = (0u64, 0u64);
    for (ia, &a) in cams.iter().enumerate() {
        for (ib, &b) in cams.iter().enumerate().skip(ia + 1) {
            for &c in cams.iter().skip(ib + 1) {
                for t in 0..frames {
                    let (Some(ab), Some(bc), Some(ac)) = (oriented(t, a, b), oriented(t, b, c), oriented(t, a, c)) else { continue };
                    triplets += 1;
                    if cycle_inconsistent(&ab, &bc, &ac) {
                        inconsistent += 1;
                    }
                }
            }
        }
    }
    MethodMetrics {
        pooled: Scores::of(frames, pooled),
        pooled_end_to_end: has_e2e.then(|| Scores::of(frames, pooled_e2e)),
        per_pair,
        ipaa: Ipaa::of(&ipaa),
        inconsistent_triplets: inconsistent,
        triplets,
    }
}

/// IDF1 and ID switches per camera against the ground truth.
fn identity_metrics(prepared: &Prepared, cameras: &[CameraIndex], a: &mut Association) {
    let truth = prepared.ground_truth.as_ref().unwrap_or(&prepared.annotations);
    let mut per_camera = Vec::with_capacity(cameras.len());
    for (k, &c) in cameras.iter().enumerate() {
        let frames: Vec<TrackFrame> = truth
            .iter()
            .zip(&prepared.annotations)
            .enumerate()
            .map(|(t, (gt, ann))| TrackFrame {
                truth: gt.boxes_in(c).into_iter().map(|(p, b)| (gt.persons[p].person_id, b)).collect(),
                predicted: ann.boxes_in(c).into_iter().zip(&a.ids[t][k]).map(|((_, b), &id)| (id, b)).collect(),
            })
            .collect();
        per_camera.push(identity_scores(c.one_based(), &frames));
    }
    let (tp, n): (u64, u64) = per_camera.iter().fold((0, 0), |(tp, n), s| (tp + s.idtp, n + s.gt_boxes + s.predicted_boxes));
    a.metrics.idf1 = if n == 0 { 0.0 } else { 2.0 * tp as f64 / n as f64 };
    a.metrics.id_switches = per_camera.iter().map(|s| s.id_switches).sum();
    let gt_boxes: u64 = per_camera.iter().map(|s| s.gt_boxes).sum();
    a.metrics.id_switches_per_100 = if gt_boxes == 0 { 0.0 } else { 100.0 * a.metrics.id_switches as f64 / gt_boxes as f64 };
    a.metrics.identity = per_camera;
    // Each box's person: the annotations' own, or the one a detection was
    // matched to (§5.2; background has a negative id).
    let mut carried: HashMap<i64, HashSet<u64>> = HashMap::new();
    for (t, ann) in prepared.annotations.iter().enumerate() {
        for (k, &c) in cameras.iter().enumerate() {
            for ((p, _), &id) in ann.boxes_in(c).into_iter().zip(&a.ids[t][k]) {
                let person = ann.persons[p].person_id;
                if person >= 0 {
                    carried.entry(person).or_default().insert(id);
                }
            }
        }
    }
    a.metrics.ids_per_person = if carried.is_empty() { 0.0 } else { carried.values().map(|v| v.len() as f64).sum::<f64>() / carried.len() as f64 };
    a.metrics.single_view_ids = a.identities.single_view_ids.len();
}

/// `metrics.md`: the multi-view result beside the pairwise baseline.
pub fn metrics_markdown(m: &AssociationMetrics) -> String {
    let mut s = format!(
        "## All-camera association ({}, {} frames, {} camera pairs{})\n\n| | pooled P % | pooled R % | pooled F1 % |{} IPAA-100 % | IPAA-90 % | IPAA-80 % | cycle-inconsistent triplets |\n|---|---|---|---|{}---|---|---|---|\n",
        m.method,
        m.frames,
        m.pairs.len(),
        if m.pair_exclusivity { "" } else { ", without pair exclusivity" },
        if m.multiview.pooled_end_to_end.is_some() { " end-to-end F1 % |" } else { "" },
        if m.multiview.pooled_end_to_end.is_some() { "---|" } else { "" },
    );
    for (name, r) in [("multi-view", &m.multiview), ("pairwise (each pair alone)", &m.pairwise)] {
        s.push_str(&format!(
            "| {name} | {:.2} | {:.2} | {:.2} |{} {:.1} | {:.1} | {:.1} | {} of {} |\n",
            100.0 * r.pooled.precision,
            100.0 * r.pooled.recall,
            100.0 * r.pooled.f1,
            r.pooled_end_to_end.map_or(String::new(), |e| format!(" {:.2} |", 100.0 * e.f1)),
            100.0 * r.ipaa.ipaa_100,
            100.0 * r.ipaa.ipaa_90,
            100.0 * r.ipaa.ipaa_80,
            r.inconsistent_triplets,
            r.triplets
        ));
    }
    s.push_str(&format!(
        "\nOver time: IDF1 {:.2} %, {} ID switches (summed over the cameras; {:.2} per 100 annotated boxes), {:.2} ids per person (fragmentation; 1 is perfect), {} ids seen in one view only.\n",
        100.0 * m.idf1,
        m.id_switches,
        m.id_switches_per_100,
        m.ids_per_person,
        m.single_view_ids
    ));
    if let Some(d) = &m.detector_pooled {
        s.push_str(&format!(
            "The detector against the annotations (IoU ≥ 0.5): recall {:.2} %, precision {:.2} %, F1 {:.2} % (IDF1 cannot exceed it: an id is right only on a matched box).\n",
            100.0 * d.recall,
            100.0 * d.precision,
            100.0 * d.f1
        ));
        if let Some(b) = m.end_to_end_bound {
            s.push_str(&format!("The end-to-end F1 these detections allow (every person detected in both views of a pair paired, nothing else): {:.2} %.\n", 100.0 * b));
        }
        if let Some(c) = &m.correct_association {
            s.push_str(&format!(
                "A correct association (every two boxes drawn round one simulated person paired, from `sources/`) scores pooled P {:.2} %, R {:.2} %, F1 {:.2} %{} under the same scoring: a box that misses its person's annotated box by IoU counts as background.\n",
                100.0 * c.pooled.precision,
                100.0 * c.pooled.recall,
                100.0 * c.pooled.f1,
                c.pooled_end_to_end.map_or(String::new(), |e| format!(" (end-to-end F1 {:.2} %)", 100.0 * e.f1))
            ));
        }
    }
    let det = |camera: usize| m.detector.as_ref().and_then(|d| d.iter().find(|x| x.camera == camera)).map_or(String::new(), |x| format!(" {:.2} |", 100.0 * x.scores.f1));
    let det_head = if m.detector.is_some() { (" detector F1 % (IDF1's bound) |", "---|") } else { ("", "") };
    s.push_str(&format!("\n| camera | IDF1 % | IDP % | IDR % | ID switches |{}\n|---|---|---|---|---|{}\n", det_head.0, det_head.1));
    for c in &m.identity {
        s.push_str(&format!("| C{} | {:.2} | {:.2} | {:.2} | {} |{}\n", c.camera, 100.0 * c.idf1, 100.0 * c.idp, 100.0 * c.idr, c.id_switches, det(c.camera)));
    }
    if let Some(g) = &m.ground_error {
        s.push_str(&format!(
            "\nFused ground positions against the annotated ones ({} single-person groups): median {:.1} cm, 90th percentile {:.1} cm, largest {:.1} cm.\n",
            g.groups, g.median_cm, g.p90_cm, g.max_cm
        ));
    }
    s.push_str("\n| pair | multi-view F1 % | pairwise F1 % |\n|---|---|---|\n");
    for (a, b) in m.multiview.per_pair.iter().zip(&m.pairwise.per_pair) {
        s.push_str(&format!("| {} | {:.2} | {:.2} |\n", a.pair, 100.0 * a.scores.f1, 100.0 * b.scores.f1));
    }
    s
}

/// `ground.csv`: `frame,id,X,Y` per person with a ground position.
pub fn ground_csv(ids: &Identities) -> String {
    let mut s = String::from("frame,id,X,Y\n");
    for f in &ids.frames {
        for p in &f.people {
            if let Some([x, y]) = p.ground {
                s.push_str(&format!("{},{},{x:.2},{y:.2}\n", f.frame, p.id));
            }
        }
    }
    s
}

/// Ground-grid points two views must both see for their pair to count as
/// overlapping (a homography needs 4; more keeps out pairs that share only a
/// sliver at the edge of the grid).
pub const MIN_SHARED_GRID_POINTS: usize = 16;

/// Every pair of `cameras` (lower camera first) whose views share at least
/// [`MIN_SHARED_GRID_POINTS`] points of the dataset's ground grid, in front
/// of both cameras and inside both images.
pub fn overlapping_pairs(ds: &Dataset, cameras: &[CameraIndex]) -> Vec<(CameraIndex, CameraIndex)> {
    overlapping_pairs_of(&ds.description, &ds.cameras, cameras)
}

/// [`overlapping_pairs`] of a rig's calibration alone (`all`: every camera
/// of the rig, 0-based order).
pub fn overlapping_pairs_of(desc: &mvassoc_datasets::DatasetDescription, all: &[Camera], cameras: &[CameraIndex]) -> Vec<(CameraIndex, CameraIndex)> {
    let grid = desc.grid_points();
    let seen: Vec<Vec<bool>> = cameras
        .iter()
        .map(|&c| {
            let cam = &all[c.0];
            grid.iter().map(|w| cam.depth(w) > 0.0 && cam.project(w).is_some_and(|p| cam.size.contains(&p))).collect()
        })
        .collect();
    let mut out = Vec::new();
    for i in 0..cameras.len() {
        for j in i + 1..cameras.len() {
            let shared = seen[i].iter().zip(&seen[j]).filter(|(a, b)| **a && **b).count();
            if shared >= MIN_SHARED_GRID_POINTS {
                out.push((cameras[i], cameras[j]));
            }
        }
    }
    out
}
