//! From correspondences to scores: box masses, the affinities of SPEC §1.7
//! and §4 (M4, M5, G and the products M4 x G, M5 x G), the gated Hungarian
//! assignment of §1.8, and the protocol of §2.

use crate::pair::PairGeometry;
use crate::views::boxes_at;
use mvassoc_assoc::bayes::BoxedMatches;
use mvassoc_assoc::eval::{FrameCounts, PairFrame, PairResult};
use mvassoc_assoc::geometric::foot_points;
use mvassoc_assoc::tracklets::{window_masses, Tracklets, DEFAULT_MIN_IOU};
use mvassoc_assoc::{assign, AffinityMatrix};
use mvassoc_datasets::{DatasetDescription, FrameAnnotations};
use mvassoc_geometry::Resize;
use mvassoc_correspondence::Correspondence;
use serde::Serialize;
use std::fmt;
use std::str::FromStr;

/// An association method.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum Method {
    /// Bayesian metric on one frame (SPEC §1.7).
    M4,
    /// Bayesian metric over a window of frames along tracklets.
    M5,
    /// Calibrated ground-plane affinity G (SPEC §4).
    Geometric,
    /// M4 x G.
    M4Geometric,
    /// M5 x G.
    M5Geometric,
}

impl Method {
    pub const ALL: [Method; 5] = [Method::M4, Method::M5, Method::Geometric, Method::M4Geometric, Method::M5Geometric];
    pub fn needs_matches(self) -> bool {
        self != Method::Geometric
    }
    fn uses_window(self) -> bool {
        matches!(self, Method::M5 | Method::M5Geometric)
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
        })
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Method::ALL
            .into_iter()
            .find(|m| m.to_string().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown method '{s}' (m4, m5, geometric, m4+geometric, m5+geometric)"))
    }
}

/// The parameters of SPEC §1 (defaults as there).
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
    /// Scale s of G, centimetres.
    pub ground_sigma_cm: f64,
}

impl Default for Config {
    fn default() -> Self {
        Self { theta: 0.0, sigma: 10.0, alpha: 1.0, tau: 0.05, window: 2, ground_sigma_cm: 50.0 }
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
}

impl PreparedPair {
    /// `correspondences`: per frame, or `None` for the geometric method alone.
    pub fn new(
        desc: &DatasetDescription,
        geom: &PairGeometry,
        annotations: &[FrameAnnotations],
        correspondences: Option<&[Vec<Correspondence>]>,
    ) -> Self {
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
                Some(c) => BoxedMatches::new(&c[t], &pf.boxes_a, &pf.boxes_b, &geom.h_ab),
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
        Self {
            a: geom.a,
            b: geom.b,
            frame_ids: annotations.iter().map(|a| a.frame.0).collect(),
            frames,
            matches,
            tracks_a,
            tracks_b,
            ground_d2,
            units_per_cm: desc.units_per_cm,
        }
    }

    /// The affinity matrix of frame `t` and the w_ij > 0 gate.
    pub fn affinity(&self, t: usize, method: Method, cfg: &Config) -> (AffinityMatrix, Option<Vec<f64>>) {
        let pf = &self.frames[t];
        let (na, nb) = (pf.boxes_a.len(), pf.boxes_b.len());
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

    /// Associates frame `t`: pairs of box indices.
    pub fn associate(&self, t: usize, method: Method, cfg: &Config) -> Vec<(usize, usize)> {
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
        let per_frame = (0..self.frames.len())
            .map(|t| FrameCounts { frame: self.frame_ids[t], counts: self.frames[t].score(&self.associate(t, method, cfg)) })
            .collect();
        PairResult::new((self.a, self.b), &method.to_string(), parameters(method, cfg), per_frame)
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
    if method.uses_ground() {
        v["ground_sigma_cm"] = cfg.ground_sigma_cm.into();
    }
    v
}
