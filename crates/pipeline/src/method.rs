//! From correspondences to scores: box masses, the affinities of docs/METHOD.md §1.7
//! and §4 (M4, M5, G and the products M4 x G, M5 x G), the gated Hungarian
//! assignment of §1.8, the protocol of §2, and the product's own methods:
//! the uncertainty-aware, self-refining `geometric` and `fused`
//! (docs/METHOD.md, "Robust geometry").

use crate::pair::PairGeometry;
use crate::views::boxes_at;
use mvassoc_assoc::bayes::BoxedMatches;
use mvassoc_assoc::counts::{Counts, FrameCounts, Scores};
use mvassoc_assoc::eval::{PairFrame, PairResult};
use mvassoc_assoc::geometric::foot_points;
use mvassoc_assoc::ground::{self, Feet, GroundModel, GroundTransfer};
use mvassoc_assoc::refine::{self, FrameFeet, RefineOptions, Refinement};
use mvassoc_assoc::tracklets::{window_masses, Tracklets, DEFAULT_MIN_IOU};
use mvassoc_assoc::{assign, assign_with_unmatched, AffinityMatrix};
use mvassoc_datasets::{DatasetDescription, FrameAnnotations};
use mvassoc_geometry::{plane_homography, Resize};
use mvassoc_correspondence::Correspondence;
use serde::Serialize;
use std::fmt;
use std::str::FromStr;

/// An association method (written in files by its name, e.g. `M4+geometric`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Method {
    /// Bayesian metric on one frame (docs/METHOD.md §1.7).
    M4,
    /// Bayesian metric over a window of frames along tracklets.
    M5,
    /// The ground-plane method: with [`GroundKind::Robust`] (default) the
    /// uncertainty-aware foot transfer, self-refined homography and unmatched
    /// option; with [`GroundKind::Fixed`] the fixed-scale G of docs/METHOD.md §4.
    Geometric,
    /// M4 x G (fixed-scale G, the paper-style product).
    M4Geometric,
    /// M5 x G (fixed-scale G, the paper-style product).
    M5Geometric,
    /// The recommended method: robust geometry plus M5's correspondence
    /// evidence, weighted by how well that evidence agrees with geometry.
    Fused,
}

/// Which ground model `geometric` uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GroundKind {
    /// Uncertainty-aware transfer with refinement and the unmatched option.
    Robust,
    /// The fixed-scale G = exp(-d²/2s²) on ground distances, with tau.
    Fixed,
}

impl Method {
    pub const ALL: [Method; 6] =
        [Method::M4, Method::M5, Method::Geometric, Method::M4Geometric, Method::M5Geometric, Method::Fused];
    pub fn needs_matches(self) -> bool {
        self != Method::Geometric
    }
    fn uses_window(self) -> bool {
        matches!(self, Method::M5 | Method::M5Geometric | Method::Fused)
    }
    fn uses_ground(self) -> bool {
        matches!(self, Method::Geometric | Method::M4Geometric | Method::M5Geometric)
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Method::M4 => "M4",
            Method::M5 => "M5",
            Method::Geometric => "geometric",
            Method::M4Geometric => "M4+geometric",
            Method::M5Geometric => "M5+geometric",
            Method::Fused => "fused",
        })
    }
}

impl Serialize for Method {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL
            .into_iter()
            .find(|m| m.to_string().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown method '{s}' (m4, m5, geometric, m4+geometric, m5+geometric, fused)"))
    }
}

/// The parameters of docs/METHOD.md §1 (defaults as there).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Config {
    /// Confidence threshold theta.
    pub theta: f64,
    /// Distance coefficient sigma, working pixels (0 = no refactoring).
    pub sigma: f64,
    /// Dirichlet prior mass alpha.
    pub alpha: f64,
    /// Assignment gate tau.
    pub tau: f64,
    /// M5 window K (annotated frames either side).
    pub window: usize,
    /// Scale s of the fixed-scale G, centimetres.
    pub ground_sigma_cm: f64,
    /// Which ground model `geometric` uses.
    pub ground_kind: GroundKind,
}

impl Default for Config {
    fn default() -> Self {
        Self { theta: 0.0, sigma: 10.0, alpha: 1.0, tau: 0.05, window: 2, ground_sigma_cm: 50.0, ground_kind: GroundKind::Robust }
    }
}

/// How the robust ground model is set up for a run (fixed before the
/// evaluation: refinement runs once per pair).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GroundSettings {
    /// The uncertainty model and gate.
    pub model: GroundModel,
    /// Re-estimate each pair's ground homography from the frames.
    pub refine: bool,
    /// Options of the refinement.
    pub options: RefineOptions,
}

impl Default for GroundSettings {
    fn default() -> Self {
        Self { model: GroundModel::default(), refine: true, options: RefineOptions::default() }
    }
}

impl Config {
    /// Rejects values the formulas cannot take.
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            ("--theta", self.theta, (0.0..=1.0).contains(&self.theta)),
            ("--sigma", self.sigma, self.sigma >= 0.0),
            ("--alpha", self.alpha, self.alpha > 0.0),
            ("--tau", self.tau, self.tau >= 0.0),
            ("--ground-sigma-cm", self.ground_sigma_cm, self.ground_sigma_cm > 0.0),
        ];
        for (name, v, ok) in checks {
            if !v.is_finite() || !ok {
                return Err(format!("{name} {v} is out of range"));
            }
        }
        Ok(())
    }
}

/// One pair ready for evaluation: everything that does not depend on the
/// configuration, computed once.
#[derive(Clone, Debug)]
pub struct PreparedPair {
    pub a: mvassoc_datasets::CameraIndex,
    pub b: mvassoc_datasets::CameraIndex,
    /// Per frame: boxes at working resolution and the ids for scoring.
    pub frames: Vec<PairFrame>,
    pub frame_ids: Vec<u32>,
    /// Per frame: correspondences reduced to boxes (empty without matches).
    pub matches: Vec<BoxedMatches>,
    pub tracks_a: Tracklets,
    pub tracks_b: Tracklets,
    /// Per frame: squared ground distances between feet (world units²),
    /// infinite where a foot is not on the ground.
    pub ground_d2: Vec<Vec<f64>>,
    /// World units per centimetre.
    pub units_per_cm: f64,
    /// Per frame: the feet of both views (robust ground model).
    pub feet: Vec<FrameFeet>,
    /// The robust ground model as set up for this run.
    pub ground: GroundSettings,
    /// The pair's ground homography from the calibration, and what
    /// refinement made of it (equal when refinement is off).
    pub refinement: Refinement,
    /// With detections: per frame, the persons with a ground-truth box in
    /// both views (the end-to-end positives of docs/METHOD.md §5.2).
    pub end_to_end_positives: Option<Vec<u64>>,
}

impl PreparedPair {
    /// `correspondences`: per frame, or `None` for the geometric method alone.
    pub fn new(
        desc: &DatasetDescription,
        geom: &PairGeometry,
        annotations: &[FrameAnnotations],
        correspondences: Option<&[Vec<Correspondence>]>,
        ground: &GroundSettings,
    ) -> anyhow::Result<Self> {
        let resize = Resize::new(desc.native_size, geom.cam_a.size);
        let frames: Vec<PairFrame> = annotations
            .iter()
            .map(|ann| {
                let (boxes_a, ids_a) = boxes_at(ann, geom.a, &resize);
                let (boxes_b, ids_b) = boxes_at(ann, geom.b, &resize);
                PairFrame { boxes_a, boxes_b, ids_a, ids_b }
            })
            .collect();
        let matches = frames
            .iter()
            .enumerate()
            .map(|(t, pf)| match correspondences {
                Some(c) => BoxedMatches::for_cameras(&c[t], &pf.boxes_a, &pf.boxes_b, &geom.h_ab, &geom.cam_a, &geom.cam_b),
                None => BoxedMatches { n_a: pf.boxes_a.len(), n_b: pf.boxes_b.len(), ..Default::default() },
            })
            .collect();
        let tracks_a = Tracklets::link(&frames.iter().map(|f| f.boxes_a.clone()).collect::<Vec<_>>(), DEFAULT_MIN_IOU);
        let tracks_b = Tracklets::link(&frames.iter().map(|f| f.boxes_b.clone()).collect::<Vec<_>>(), DEFAULT_MIN_IOU);
        let ground_d2 = frames
            .iter()
            .map(|pf| {
                let fa = foot_points(&geom.cam_a, &pf.boxes_a);
                let fb = foot_points(&geom.cam_b, &pf.boxes_b);
                let mut d = Vec::with_capacity(fa.len() * fb.len());
                for p in &fa {
                    for q in &fb {
                        d.push(match (p, q) {
                            (Some(p), Some(q)) => (p.x - q.x).powi(2) + (p.y - q.y).powi(2),
                            _ => f64::INFINITY,
                        });
                    }
                }
                d
            })
            .collect();
        // Boxes stay in the images as given (scoring, tracklets, box
        // membership); the feet the homographies carry are ideal pixels
        // (docs/METHOD.md §0.1), as foot_points' back-projection undistorts.
        let feet: Vec<FrameFeet> = frames
            .iter()
            .map(|pf| FrameFeet { a: Feet::seen_by(&geom.cam_a, &pf.boxes_a), b: Feet::seen_by(&geom.cam_b, &pf.boxes_b) })
            .collect();
        let h0 = plane_homography(&geom.cam_a, &geom.cam_b, 0.0)
            .map_err(|e| anyhow::anyhow!("pair ({}): the ground plane homography: {e}", geom.label()))?;
        let refinement = if ground.refine {
            refine::refine(&h0, &feet, &ground.model, &ground.options)
        } else {
            refine::unrefined(&h0, &feet, &ground.model)
        };
        Ok(Self {
            a: geom.a,
            b: geom.b,
            frame_ids: annotations.iter().map(|a| a.frame.0).collect(),
            frames,
            matches,
            tracks_a,
            tracks_b,
            ground_d2,
            units_per_cm: desc.units_per_cm,
            feet,
            ground: *ground,
            refinement,
            end_to_end_positives: None,
        })
    }

    /// The same pair with refinement switched on or off (the matching and
    /// everything else reused).
    pub fn with_refinement(&self, refine: bool) -> Self {
        let h0 = mvassoc_geometry::Homography::from_row_major(self.refinement.initial);
        let ground = GroundSettings { refine, ..self.ground };
        let refinement = if refine {
            refine::refine(&h0, &self.feet, &ground.model, &ground.options)
        } else {
            refine::unrefined(&h0, &self.feet, &ground.model)
        };
        Self { ground, refinement, ..self.clone() }
    }

    /// The robust model for the final association: the configured one,
    /// widened or narrowed to the spread refinement measured.
    pub fn final_model(&self) -> GroundModel {
        self.ground.model.scaled(self.refinement.uncertainty_scale)
    }

    /// The ground transfer used for the final association.
    pub fn transfer(&self) -> &GroundTransfer {
        &self.refinement.transfer
    }

    /// Robust `d²` of every box pair of frame `t`, row-major.
    pub fn robust_d2(&self, t: usize) -> Vec<f64> {
        self.transfer().d2_matrix(&self.feet[t].a, &self.feet[t].b, &self.final_model())
    }

    /// M5's evidence for `fused` at frame `t`: `ln(A_ij (n_a + 1)(n_b + 1))`,
    /// the log-ratio of the M5 affinity to its value without any
    /// correspondence, bounded to ±[`EVIDENCE_BOUND`] (row-major).
    pub fn evidence(&self, t: usize, cfg: &Config) -> Vec<f64> {
        let masses = window_masses(&self.matches, &self.tracks_a, &self.tracks_b, t, cfg.window, cfg.theta, cfg.sigma);
        let a = masses.bayes_affinity(cfg.alpha);
        let k = ((masses.n_a + 1) * (masses.n_b + 1)) as f64;
        a.as_slice().iter().map(|v| (v * k).ln().clamp(-EVIDENCE_BOUND, EVIDENCE_BOUND)).collect()
    }

    /// How much `fused` trusts the correspondence evidence on this pair:
    /// the weight of a logistic regression that tells, from the evidence
    /// alone, the geometric association's confident pairs (Mahalanobis
    /// distance below 1) from every
    /// rival in the same row or column. Bounded to [0, 1]; 0 when the
    /// evidence does not separate them (or there is nothing to learn from).
    pub fn evidence_weight(&self, cfg: &Config) -> f64 {
        let m = self.final_model();
        let mut xs = Vec::new();
        let mut ys = Vec::new();
        for t in 0..self.frames.len() {
            let f = &self.feet[t];
            let nb = f.b.len();
            let ev = self.evidence(t, cfg);
            for (i, j) in refine::associate(self.transfer(), f, &m, None) {
                // Confident: within one standard deviation (the Mahalanobis
                // part of the cost, without its log-determinant).
                if self.transfer().terms(&f.a, i, &f.b, j, &m).0 >= 1.0 {
                    continue;
                }
                xs.push(ev[i * nb + j]);
                ys.push(1.0);
                for jj in (0..nb).filter(|&jj| jj != j) {
                    xs.push(ev[i * nb + jj]);
                    ys.push(0.0);
                }
                for ii in (0..f.a.len()).filter(|&ii| ii != i) {
                    xs.push(ev[ii * nb + j]);
                    ys.push(0.0);
                }
            }
        }
        logistic_slope(&xs, &ys).clamp(0.0, 1.0)
    }

    /// The affinity matrix of frame `t` and the w_ij > 0 gate (the paper's
    /// methods and the fixed-scale G; the robust methods use [`Self::scores`]).
    pub fn affinity(&self, t: usize, method: Method, cfg: &Config) -> (AffinityMatrix, Option<Vec<f64>>) {
        let pf = &self.frames[t];
        let (na, nb) = (pf.boxes_a.len(), pf.boxes_b.len());
        if self.is_robust(method, cfg) {
            return (ground::affinity(na, nb, &self.robust_d2(t)), None);
        }
        let ground = || {
            let s = cfg.ground_sigma_cm * self.units_per_cm;
            let k = 1.0 / (2.0 * s * s);
            AffinityMatrix::from_row_major(na, nb, self.ground_d2[t].iter().map(|d| (-d * k).exp()).collect())
        };
        if method == Method::Geometric {
            return (ground(), None);
        }
        let masses = if method.uses_window() {
            window_masses(&self.matches, &self.tracks_a, &self.tracks_b, t, cfg.window, cfg.theta, cfg.sigma)
        } else {
            self.matches[t].masses(cfg.theta, cfg.sigma)
        };
        let mut a = masses.bayes_affinity(cfg.alpha);
        if method.uses_ground() {
            a = a.hadamard(&ground());
        }
        (a, Some(masses.w))
    }

    /// Whether `method` uses the robust ground model's scores (fused, and
    /// geometric with the robust ground model).
    pub fn is_robust(&self, method: Method, cfg: &Config) -> bool {
        method == Method::Fused || (method == Method::Geometric && cfg.ground_kind == GroundKind::Robust)
    }

    /// The assignment scores of the robust methods at frame `t` (log-likelihood
    /// ratios; `evidence_weight` is the fused method's weight of M5 evidence).
    pub fn scores(&self, t: usize, evidence: Option<(f64, &Config)>) -> AffinityMatrix {
        let f = &self.feet[t];
        let (na, nb) = (f.a.len(), f.b.len());
        let mut s = ground::scores(na, nb, &self.robust_d2(t), self.final_model().gate);
        if let Some((lambda, cfg)) = evidence.filter(|(l, _)| *l > 0.0) {
            let ev = self.evidence(t, cfg);
            s = AffinityMatrix::from_fn(na, nb, |i, j| s.get(i, j) + lambda * ev[i * nb + j]);
        }
        s
    }

    /// Associates frame `t`: pairs of box indices.
    pub fn associate(&self, t: usize, method: Method, cfg: &Config) -> Vec<(usize, usize)> {
        let lambda = (method == Method::Fused).then(|| self.evidence_weight(cfg));
        self.associate_with(t, method, cfg, lambda)
    }

    /// [`Self::associate`] with the fused method's evidence weight given.
    pub fn associate_with(&self, t: usize, method: Method, cfg: &Config, lambda: Option<f64>) -> Vec<(usize, usize)> {
        if self.is_robust(method, cfg) {
            let s = self.scores(t, lambda.map(|l| (l, cfg)));
            let (na, nb) = (s.rows(), s.cols());
            return assign_with_unmatched(&s, &vec![0.0; na], &vec![0.0; nb])
                .expect("scores are finite")
                .into_iter()
                .map(|x| (x.i, x.j))
                .collect();
        }
        let (a, w) = self.affinity(t, method, cfg);
        let nb = a.cols();
        assign(&a, cfg.tau, |i, j| w.as_ref().is_none_or(|w| w[i * nb + j] > 0.0))
            .expect("affinities are finite")
            .into_iter()
            .map(|x| (x.i, x.j))
            .collect()
    }

    /// Scores a method and configuration over all frames of the pair.
    pub fn evaluate(&self, method: Method, cfg: &Config) -> PairResult {
        let lambda = (method == Method::Fused).then(|| self.evidence_weight(cfg));
        let per_frame: Vec<FrameCounts> = (0..self.frames.len())
            .map(|t| FrameCounts {
                frame: self.frame_ids[t],
                counts: self.frames[t].score(&self.associate_with(t, method, cfg, lambda)),
            })
            .collect();
        let end_to_end = self.end_to_end_positives.as_ref().map(|pos| {
            let frames: Vec<FrameCounts> = per_frame
                .iter()
                .zip(pos)
                .map(|(f, &p)| FrameCounts { frame: f.frame, counts: Counts { fn_: p.saturating_sub(f.counts.tp), ..f.counts } })
                .collect();
            Scores::pooled(&frames)
        });
        let mut params = parameters(method, cfg);
        if self.is_robust(method, cfg) {
            params["ground_model"] = serde_json::to_value(self.ground.model).expect("serialisable");
            params["refine"] = self.ground.refine.into();
        }
        if let Some(l) = lambda {
            params["evidence_weight"] = l.into();
        }
        let mut r = PairResult::new((self.a, self.b), &method.to_string(), params, per_frame);
        if self.is_robust(method, cfg) {
            r.refinement = Some(self.refinement.clone());
        }
        if let Some(e) = end_to_end {
            r.association = Some(r.scores);
            r.end_to_end = Some(e);
            r.end_to_end_bound = mvassoc_assoc::eval::end_to_end_bound(&r.scores, &e);
        }
        r
    }
}

/// Bound of the fused method's evidence term (a factor of e^4 ≈ 55 either way).
pub const EVIDENCE_BOUND: f64 = 4.0;

/// The slope of a one-feature logistic regression `P(y = 1) = σ(b + w x)`
/// fitted by Newton's method (with a small ridge on `w` so a perfectly
/// separating feature gives a finite slope); 0 without both classes.
pub fn logistic_slope(xs: &[f64], ys: &[f64]) -> f64 {
    logistic_slope_weighted(xs, ys, |_| 1.0)
}

/// [`logistic_slope`] with a weight per sample (`weight(k)` for sample k):
/// a weight of n counts as n equal samples, so binned samples fit as the
/// samples would (the online `fused` keeps its samples binned). With unit
/// weights the arithmetic is exactly [`logistic_slope`]'s.
pub fn logistic_slope_weighted(xs: &[f64], ys: &[f64], weight: impl Fn(usize) -> f64) -> f64 {
    let total: f64 = (0..xs.len()).map(&weight).sum();
    let pos: f64 = (0..xs.len()).filter(|&k| ys[k] > 0.5).map(&weight).sum();
    if pos == 0.0 || pos == total {
        return 0.0;
    }
    let (mut b, mut w) = (0.0f64, 0.0f64);
    let ridge = 1e-2 * total;
    for _ in 0..50 {
        let (mut gb, mut gw, mut hbb, mut hbw, mut hww) = (0.0, -ridge * w, 0.0, 0.0, ridge);
        for (k, (&x, &y)) in xs.iter().zip(ys).enumerate() {
            let n = weight(k);
            let p = 1.0 / (1.0 + (-(b + w * x)).exp());
            let r = y - p;
            let v = p * (1.0 - p);
            gb += n * r;
            gw += n * r * x;
            hbb += n * v;
            hbw += n * v * x;
            hww += n * v * x * x;
        }
        let det = hbb * hww - hbw * hbw;
        if det.abs() < 1e-12 {
            break;
        }
        let (db, dw) = ((hww * gb - hbw * gw) / det, (hbb * gw - hbw * gb) / det);
        b += db;
        w += dw;
        if db.abs() + dw.abs() < 1e-9 {
            break;
        }
    }
    if w.is_finite() {
        w
    } else {
        0.0
    }
}

/// The parameters that matter for a method, as results.json records them.
pub fn parameters(method: Method, cfg: &Config) -> serde_json::Value {
    let mut v = serde_json::json!({ "tau": cfg.tau });
    if method.needs_matches() {
        v["theta"] = cfg.theta.into();
        v["sigma"] = cfg.sigma.into();
        v["alpha"] = cfg.alpha.into();
    }
    if method.uses_window() {
        v["window"] = cfg.window.into();
    }
    if method.uses_ground() && !(method == Method::Geometric && cfg.ground_kind == GroundKind::Robust) {
        v["ground_sigma_cm"] = cfg.ground_sigma_cm.into();
    }
    if method == Method::Geometric {
        v["ground_kind"] = serde_json::to_value(cfg.ground_kind).expect("serialisable");
    }
    if method == Method::Geometric && cfg.ground_kind == GroundKind::Robust || method == Method::Fused {
        v.as_object_mut().expect("object").remove("tau");
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logistic_slope_is_positive_for_informative_evidence_and_zero_without_it() {
        // Positives have high evidence, negatives low, with overlap.
        let xs: Vec<f64> = (0..200).map(|k| if k < 100 { 2.0 + (k % 7) as f64 * 0.3 - 1.0 } else { -1.0 + (k % 5) as f64 * 0.4 }).collect();
        let ys: Vec<f64> = (0..200).map(|k| if k < 100 { 1.0 } else { 0.0 }).collect();
        let w = logistic_slope(&xs, &ys);
        assert!(w > 0.5, "{w}");
        // Evidence unrelated to the label: slope near 0.
        let noise: Vec<f64> = (0..200).map(|k| ((k * 37) % 11) as f64 - 5.0).collect();
        assert!(logistic_slope(&noise, &ys).abs() < 0.2);
        // Evidence pointing the wrong way: negative (fused clamps it to 0).
        let flipped: Vec<f64> = xs.iter().map(|x| -x).collect();
        assert!(logistic_slope(&flipped, &ys) < 0.0);
        // One class only: nothing to learn.
        assert_eq!(logistic_slope(&xs[..100], &ys[..100]), 0.0);
    }

    #[test]
    fn methods_parse_and_print_by_name() {
        for m in Method::ALL {
            assert_eq!(m.to_string().parse::<Method>(), Ok(m));
            assert_eq!(serde_json::to_value(m).unwrap(), m.to_string());
        }
        assert!("g".parse::<Method>().unwrap_err().contains("fused"));
    }
}
