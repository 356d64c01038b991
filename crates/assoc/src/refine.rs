//! Self-refinement of a pair's ground homography from what the frames show
//! (docs/METHOD.md, "Robust geometry"). A calibration that is off moves
//! every transferred foot point; the feet of the people both views see are,
//! over many frames, hundreds of correspondences of the ground plane, so the
//! pair's ground homography can be re-estimated from them — provided the
//! association that pairs them is right, which is what a poor calibration
//! breaks. Hence two stages:
//!
//! 1. **Search** (bootstrap from a poor start): candidate foot pairs are all
//!    box pairs of the frames within a wide gate of the calibration's
//!    prediction (the model's uncertainties times `search_scale`); RANSAC
//!    draws 4 candidates (weighted by their wide-gate likelihood) to a
//!    homography and scores it by how many boxes of view a then have a
//!    partner inside the normal gate (an MSAC sum of `(g² − d²) / 2`). The
//!    true pairs of all frames agree on one homography; wrong candidates do
//!    not, so the search finds it even when most candidates are wrong.
//! 2. **Polish**: associate every frame under the current homography (with
//!    the explicit unmatched option), refit the homography to the associated
//!    feet by weighted least squares (weights: the inverse foot variance and
//!    a Cauchy factor on the pair's distance), repeat until the association
//!    no longer changes. The gate is annealed from wide to the model's own
//!    over the first iterations, so a start that is off by more than the
//!    normal gate still converges.
//!
//! Both the calibration's homography and the search's are polished; the one
//! whose association scores higher over all frames is kept (so with an exact
//! calibration refinement cannot do worse than not refining by more than the
//! fit's noise).

use crate::ground::{score, CarriedFeet, Feet, GroundModel, GroundTransfer};
use crate::{assign_with_unmatched, AffinityMatrix};
use mvassoc_geometry::{fit_homography_weighted, homography_from_4, Homography, Pixel};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;

/// The feet of one frame in both views of a pair (working resolution).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameFeet {
    /// View a.
    pub a: Feet,
    /// View b.
    pub b: Feet,
}

/// Options of the refinement.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RefineOptions {
    /// How much wider than the model the search looks for candidate pairs.
    pub search_scale: f64,
    /// RANSAC hypotheses.
    pub ransac_iterations: usize,
    /// At most this many frames (evenly spaced) feed the search.
    pub search_frames: usize,
    /// Polish iterations at most.
    pub max_iterations: usize,
    /// Fewer associated pairs than this: the data cannot fix 8 parameters
    /// reliably, and the calibration's homography is kept.
    pub min_pairs: usize,
    /// Seed of the search: the refinement is deterministic.
    pub seed: u64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self { search_scale: 4.0, ransac_iterations: 1500, search_frames: 60, max_iterations: 25, min_pairs: 12, seed: 0x5EED }
    }
}

/// Where the kept homography started from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Start {
    /// The calibration's homography, polished.
    Calibration,
    /// The robust search's homography, polished.
    Search,
    /// Not refined (too few associated pairs, or refinement off).
    Unrefined,
}

/// What refinement did to one pair.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Refinement {
    /// The calibration's ground homography (a → b, row-major).
    pub initial: [f64; 9],
    /// The refined one (row-major); equal to `initial` when not refined.
    pub refined: [f64; 9],
    /// Median foot transfer residual |H f_a − f_b| in pixels of b over the
    /// final association's pairs, under the calibration's homography.
    pub residual_before_px: Option<f64>,
    /// The same under the refined homography.
    pub residual_after_px: Option<f64>,
    /// Associated pairs over all frames (the final association).
    pub pairs: usize,
    /// Polish iterations run.
    pub iterations: usize,
    /// Which start was kept.
    pub start: Start,
    /// Scale of the model's standard deviations that the residuals of the
    /// final pairs call for (1 = as configured; used for the final association).
    pub uncertainty_scale: f64,
    #[serde(skip)]
    /// The refined transfer, ready to use.
    pub transfer: GroundTransfer,
}

/// Associates one frame: pairs with the largest total score, each box free
/// to stay unmatched. `extra` (row-major, optional) is added to the scores.
pub fn associate(gt: &GroundTransfer, f: &FrameFeet, m: &GroundModel, extra: Option<&[f64]>) -> Vec<(usize, usize)> {
    associate_carried(gt, &gt.carry(&f.a, &f.b), f, m, extra)
}

/// [`associate`] with the frame's feet already carried by `gt`.
fn associate_carried(gt: &GroundTransfer, c: &CarriedFeet, f: &FrameFeet, m: &GroundModel, extra: Option<&[f64]>) -> Vec<(usize, usize)> {
    let (na, nb) = (f.a.len(), f.b.len());
    let s = AffinityMatrix::from_fn(na, nb, |i, j| {
        let g = score(gt.d2_carried(c, &f.a, i, &f.b, j, m), m.gate).max(-1e6);
        g + extra.map_or(0.0, |e| e[i * nb + j])
    });
    assign_with_unmatched(&s, &vec![0.0; na], &vec![0.0; nb])
        .expect("scores are finite by construction")
        .into_iter()
        .map(|a| (a.i, a.j))
        .collect()
}

/// The association of every frame and its total score.
fn associate_all(gt: &GroundTransfer, frames: &[FrameFeet], m: &GroundModel) -> (Vec<Vec<(usize, usize)>>, f64) {
    let per: Vec<(Vec<(usize, usize)>, f64)> = frames
        .par_iter()
        .map(|f| {
            let c = gt.carry(&f.a, &f.b);
            let pairs = associate_carried(gt, &c, f, m, None);
            let total = pairs.iter().map(|&(i, j)| score(gt.d2_carried(&c, &f.a, i, &f.b, j, m), m.gate)).sum();
            (pairs, total)
        })
        .collect();
    let total = per.iter().map(|p| p.1).sum();
    (per.into_iter().map(|p| p.0).collect(), total)
}

fn hint(frames: &[FrameFeet]) -> Vec<Pixel> {
    frames.iter().flat_map(|f| f.a.points.iter().copied()).collect()
}

/// The refit to the associated feet: iteratively re-weighted least squares
/// (a few rounds with the association fixed), each pair weighted by its
/// inverse foot variance (the DLT residual is about a pixel error in b) times
/// a Cauchy factor `1 / (1 + d²)` on its Mahalanobis distance under the
/// current homography, so a wrong pair a few deviations off pulls little.
fn refit(gt: &GroundTransfer, frames: &[FrameFeet], assoc: &[Vec<(usize, usize)>], m: &GroundModel) -> Option<Homography> {
    let hints = hint(frames);
    let (mut src, mut dst, mut var) = (Vec::new(), Vec::new(), Vec::new());
    let mut idx = Vec::new();
    for (t, (f, pairs)) in frames.iter().zip(assoc).enumerate() {
        for &(i, j) in pairs {
            src.push(f.a.points[i]);
            dst.push(f.b.points[j]);
            var.push((f.b.variance(j, m) + f.a.variance(i, m)).max(1e-9));
            idx.push((t, i, j));
        }
    }
    let mut cur = *gt;
    let mut h = None;
    for _ in 0..3 {
        let w: Vec<f64> = idx
            .iter()
            .zip(&var)
            .map(|(&(t, i, j), v)| {
                let d2 = cur.terms(&frames[t].a, i, &frames[t].b, j, m).0;
                if d2.is_finite() {
                    1.0 / v / (1.0 + d2)
                } else {
                    0.0
                }
            })
            .collect();
        let next = fit_homography_weighted(&src, &dst, &w).ok()?;
        h = Some(next);
        cur = GroundTransfer::new(next, &hints)?;
    }
    h
}

/// Polishes `start`: associate, refit, until the association is stable.
/// The model's deviations are annealed from `anneal` times down to 1.
fn polish(
    start: &GroundTransfer,
    frames: &[FrameFeet],
    m: &GroundModel,
    anneal: f64,
    opts: &RefineOptions,
) -> (GroundTransfer, usize) {
    let hints = hint(frames);
    let mut gt = *start;
    let mut scale = anneal.max(1.0);
    let mut last: Option<Vec<Vec<(usize, usize)>>> = None;
    let mut it = 0;
    while it < opts.max_iterations {
        it += 1;
        let mk = m.scaled(scale);
        let (assoc, _) = associate_all(&gt, frames, &mk);
        let n: usize = assoc.iter().map(Vec::len).sum();
        if n < opts.min_pairs {
            break;
        }
        let Some(h) = refit(&gt, frames, &assoc, &mk) else { break };
        let Some(next) = GroundTransfer::new(h, &hints) else { break };
        gt = next;
        let stable = scale == 1.0 && last.as_ref() == Some(&assoc);
        last = Some(assoc);
        if stable {
            break;
        }
        scale = (scale * 0.6).max(1.0);
    }
    (gt, it)
}

/// One candidate foot pair of the search.
struct Candidate {
    frame: usize,
    i: usize,
    j: usize,
}

/// The robust search: RANSAC over candidate foot pairs of many frames.
fn search(start: &GroundTransfer, frames: &[FrameFeet], m: &GroundModel, opts: &RefineOptions) -> Option<GroundTransfer> {
    let step = frames.len().div_ceil(opts.search_frames.max(1)).max(1);
    let used: Vec<usize> = (0..frames.len()).step_by(step).collect();
    let wide = m.scaled(opts.search_scale);
    let mut cands: Vec<Candidate> = Vec::new();
    let mut weights: Vec<f64> = Vec::new();
    for &t in &used {
        let f = &frames[t];
        let c = start.carry(&f.a, &f.b);
        for i in 0..f.a.len() {
            for j in 0..f.b.len() {
                let d2 = start.d2_carried(&c, &f.a, i, &f.b, j, &wide);
                if d2 < wide.gate * wide.gate {
                    cands.push(Candidate { frame: t, i, j });
                    weights.push((-0.5 * d2).exp());
                }
            }
        }
    }
    if cands.len() < 4 {
        return None;
    }
    // Cumulative weights for sampling proportional to the wide likelihood.
    let mut cum = Vec::with_capacity(weights.len());
    let mut acc = 0.0;
    for w in &weights {
        acc += w;
        cum.push(acc);
    }
    let draw = |rng: &mut rand_chacha::ChaCha8Rng| -> usize {
        let u = rng.random::<f64>() * acc;
        cum.partition_point(|&c| c < u).min(cum.len() - 1)
    };
    // Boxes of a grouped with their candidates, for scoring.
    let mut groups: Vec<(usize, usize, Vec<usize>)> = Vec::new();
    for c in &cands {
        match groups.last_mut() {
            Some(g) if g.0 == c.frame && g.1 == c.i => g.2.push(c.j),
            _ => groups.push((c.frame, c.i, vec![c.j])),
        }
    }
    let msac = |gt: &GroundTransfer| -> f64 {
        // The groups come frame by frame: each frame's feet are carried once.
        let mut carried: Option<(usize, CarriedFeet)> = None;
        let mut total = 0.0;
        for (t, i, js) in &groups {
            let f = &frames[*t];
            if carried.as_ref().map(|c| c.0) != Some(*t) {
                carried = Some((*t, gt.carry(&f.a, &f.b)));
            }
            let c = &carried.as_ref().expect("just set").1;
            total += js.iter().map(|&j| score(gt.d2_carried(c, &f.a, *i, &f.b, j, m), m.gate)).fold(0.0f64, f64::max);
        }
        total
    };
    let hints = hint(frames);
    let mut best = (msac(start), *start);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed);
    // Hypotheses are drawn sequentially (deterministic), scored in parallel.
    let batch = 64;
    let mut done = 0;
    while done < opts.ransac_iterations {
        let n = batch.min(opts.ransac_iterations - done);
        done += n;
        let hyps: Vec<GroundTransfer> = (0..n)
            .filter_map(|_| {
                let mut idx = [0usize; 4];
                let mut k = 0;
                let mut tries = 0;
                while k < 4 && tries < 64 {
                    tries += 1;
                    let c = draw(&mut rng);
                    let clash = idx[..k].iter().any(|&o| {
                        let (p, q) = (&cands[o], &cands[c]);
                        p.frame == q.frame && (p.i == q.i || p.j == q.j)
                    });
                    if !clash {
                        idx[k] = c;
                        k += 1;
                    }
                }
                if k < 4 {
                    return None;
                }
                let src = idx.map(|c| frames[cands[c].frame].a.points[cands[c].i]);
                let dst = idx.map(|c| frames[cands[c].frame].b.points[cands[c].j]);
                // Feet closer than a few pixels make an ill-conditioned sample.
                for x in 0..4 {
                    for y in x + 1..4 {
                        if (src[x] - src[y]).norm() < 8.0 || (dst[x] - dst[y]).norm() < 8.0 {
                            return None;
                        }
                    }
                }
                GroundTransfer::new(homography_from_4(&src, &dst)?, &hints)
            })
            .collect();
        let scored: Vec<(f64, GroundTransfer)> = hyps.into_par_iter().map(|gt| (msac(&gt), gt)).collect();
        for (s, gt) in scored {
            if s > best.0 {
                best = (s, gt);
            }
        }
    }
    Some(best.1)
}

/// Median of a list (`None` when empty).
fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// The median of χ² with 2 degrees of freedom: `d²` of correct pairs under
/// a model that describes them has this median.
const CHI2_2_MEDIAN: f64 = 1.386_294_361_119_890_6; // 2 ln 2

/// What the search's homography must gain in association score over the
/// calibration's (polished or not) to be kept, with `pairs` associated pairs:
/// BIC's `(k / 2) ln n` for its k = 8 parameters. Without it a short clip's
/// few pairs bought any homography that fitted them a little better: on
/// 5-frame clips (22 people, exact or 0.25° / 5 cm calibrations) the far pair
/// (5,6) fell to 76-93 % association F1 with annotation boxes where the
/// calibration alone gave 100 % (BENCHMARKS "Short clips"). The calibration
/// polished where it stands need only do better than the calibration: at the
/// full penalty too, 20-frame scenes at 0.25° / 5 cm lost refinements they
/// needed (pooled F1 of the paper pairs 99.94 → 99.72 %).
pub fn refinement_penalty(pairs: usize) -> f64 {
    4.0 * (pairs.max(2) as f64).ln()
}

/// Refines the pair's ground homography `h0` (a → b, from the calibration)
/// from the feet of all frames.
pub fn refine(h0: &Homography, frames: &[FrameFeet], m: &GroundModel, opts: &RefineOptions) -> Refinement {
    let hints = hint(frames);
    let start = GroundTransfer::new(*h0, &hints).expect("the calibration's ground homography is invertible");
    let (pol_cal, it_cal) = polish(&start, frames, m, opts.search_scale, opts);
    let (assoc_cal, score_cal) = associate_all(&pol_cal, frames, m);
    let (_, score_unrefined) = associate_all(&start, frames, m);
    // The search's homography, from anywhere in the wide gate, must pay for
    // the 8 parameters it moves: its association score (a log-likelihood
    // ratio per box, ground::score) must gain more than BIC's (k / 2) ln n
    // over the calibration's; the calibration polished where it stands need
    // only do better than the calibration.
    let mut kept = (pol_cal, it_cal, Start::Calibration, score_cal - score_unrefined);
    if let Some(found) = search(&start, frames, m, opts) {
        let (pol, it) = polish(&found, frames, m, 2.0, opts);
        let (assoc, s) = associate_all(&pol, frames, m);
        let n: usize = assoc.iter().chain(&assoc_cal).map(Vec::len).sum::<usize>() / 2;
        if s - score_cal.max(score_unrefined) > refinement_penalty(n) {
            kept = (pol, it, Start::Search, s - score_unrefined);
        }
    }
    let (gt, iterations, start_kind, gain) = kept;
    let (assoc, _) = associate_all(&gt, frames, m);
    let pairs: usize = assoc.iter().map(Vec::len).sum();
    if pairs < opts.min_pairs || gain <= 0.0 {
        // What the calibration says, uncertainty included.
        return unrefined(h0, frames, m);
    }
    finish(h0, &start, gt, frames, m, iterations, start_kind)
}

/// The report of a pair that is not refined (`--no-refine`).
pub fn unrefined(h0: &Homography, frames: &[FrameFeet], m: &GroundModel) -> Refinement {
    let start = GroundTransfer::new(*h0, &hint(frames)).expect("the calibration's ground homography is invertible");
    let mut r = finish(h0, &start, start, frames, m, 0, Start::Unrefined);
    r.uncertainty_scale = 1.0;
    r
}

fn finish(
    h0: &Homography,
    start: &GroundTransfer,
    gt: GroundTransfer,
    frames: &[FrameFeet],
    m: &GroundModel,
    iterations: usize,
    start_kind: Start,
) -> Refinement {
    let (assoc, _) = associate_all(&gt, frames, m);
    let mut before = Vec::new();
    let mut after = Vec::new();
    let mut d2s = Vec::new();
    for (f, pairs) in frames.iter().zip(&assoc) {
        for &(i, j) in pairs {
            before.push(start.transfer_px(&f.a.points[i], &f.b.points[j]));
            after.push(gt.transfer_px(&f.a.points[i], &f.b.points[j]));
            d2s.push(gt.terms(&f.a, i, &f.b, j, m).0);
        }
    }
    let pairs = before.len();
    // How wide the final pairs actually spread, in the model's deviations;
    // bounded so a few frames cannot make the gate absurd either way.
    let uncertainty_scale = median(d2s).map_or(1.0, |md| (md / CHI2_2_MEDIAN).sqrt().clamp(0.7, 2.0));
    Refinement {
        initial: Homography::normalised(h0.0).row_major(),
        refined: Homography::normalised(gt.h_ab.0).row_major(),
        residual_before_px: median(before),
        residual_after_px: median(after),
        pairs,
        iterations,
        start: start_kind,
        uncertainty_scale,
        transfer: gt,
    }
}
