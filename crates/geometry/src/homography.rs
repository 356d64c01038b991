//! Homographies: the closed form induced by a plane, the paper's fit from
//! projected grid points, and a robust general fit (Hartley-normalised DLT
//! inside RANSAC, then a least-squares refit on the inliers).
//!
//! Hand-written rather than taken from a crate: no maintained Rust crate offers
//! a RANSAC homography with a normalised DLT refit on hundreds of thousands of
//! points (the paper's grid), and the whole piece is ~200 lines on nalgebra.

use crate::camera::Camera;
use crate::types::{ImageSize, Pixel, WorldPoint};
use crate::GeometryError;
use nalgebra::{Matrix3, SMatrix, SymmetricEigen, Vector3};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

/// A planar homography between two images, `q ~ H p`. The matrix is public:
/// its scale is arbitrary, but its sign matters to [`Homography::apply_in_front`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Homography(
    /// The 3x3 matrix, acting on homogeneous pixels `(x, y, 1)`.
    pub Matrix3<f64>,
);

impl Homography {
    /// Scales the matrix so that its bottom-right entry is 1 (when it can).
    pub fn normalised(m: Matrix3<f64>) -> Self {
        let s = if m[(2, 2)].abs() > 1e-12 { m[(2, 2)] } else { m.norm() };
        Homography(m / s)
    }
    /// The 3x3 matrix.
    pub fn matrix(&self) -> &Matrix3<f64> {
        &self.0
    }
    /// Maps a pixel; `None` when it goes to infinity (the line at infinity).
    pub fn apply(&self, p: &Pixel) -> Option<Pixel> {
        let q = self.0 * Vector3::new(p.x, p.y, 1.0);
        if q.z.abs() < 1e-12 {
            return None;
        }
        Some(Pixel::new(q.x / q.z, q.y / q.z))
    }
    /// Like [`apply`](Self::apply), but also `None` when the point lands on
    /// the wrong side of the line at infinity (w < 0 for a homography built
    /// with positive orientation, i.e. behind the second camera).
    pub fn apply_in_front(&self, p: &Pixel) -> Option<Pixel> {
        let q = self.0 * Vector3::new(p.x, p.y, 1.0);
        if q.z <= 1e-12 {
            return None;
        }
        Some(Pixel::new(q.x / q.z, q.y / q.z))
    }
    /// The homography of the opposite direction (normalised), `None` when singular.
    pub fn inverse(&self) -> Option<Homography> {
        self.0.try_inverse().map(Homography::normalised)
    }
    /// The 2x2 Jacobian of the mapping at `p` (how a small pixel step at `p`
    /// moves its image); `None` where `p` maps to infinity. Used to carry a
    /// pixel uncertainty of one view into the other.
    pub fn jacobian(&self, p: &Pixel) -> Option<nalgebra::Matrix2<f64>> {
        let m = &self.0;
        let q = m * Vector3::new(p.x, p.y, 1.0);
        if q.z.abs() < 1e-12 {
            return None;
        }
        let (u, v, w) = (q.x / q.z, q.y / q.z, q.z);
        Some(nalgebra::Matrix2::new(
            (m[(0, 0)] - u * m[(2, 0)]) / w,
            (m[(0, 1)] - u * m[(2, 1)]) / w,
            (m[(1, 0)] - v * m[(2, 0)]) / w,
            (m[(1, 1)] - v * m[(2, 1)]) / w,
        ))
    }
    /// The rows of the matrix, row-major.
    pub fn row_major(&self) -> [f64; 9] {
        let m = &self.0;
        [m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 0)], m[(1, 1)], m[(1, 2)], m[(2, 0)], m[(2, 1)], m[(2, 2)]]
    }
    /// The homography of a row-major matrix (the inverse of [`Self::row_major`]).
    pub fn from_row_major(m: [f64; 9]) -> Self {
        Homography(Matrix3::from_row_slice(&m))
    }
}

/// The homography from view a to view b induced by the plane Z = h:
/// `H = K_b [r1 r2 (h r3 + t)]_b ([r1 r2 (h r3 + t)]_a)^-1 K_a^-1`.
/// Its sign is chosen so that `w > 0` for points of the plane in front of
/// camera b when they are in front of camera a.
pub fn plane_homography(a: &Camera, b: &Camera, h: f64) -> Result<Homography, GeometryError> {
    let pa = a.plane_to_image(h);
    let pb = b.plane_to_image(h);
    let pa_inv = pa
        .try_inverse()
        .ok_or_else(|| GeometryError::Degenerate(format!("camera a sees the plane Z = {h} edge-on")))?;
    let m = pb * pa_inv;
    // Fix the orientation with a plane point in front of both cameras, if any:
    // the point straight below camera a's centre projected by a is not always
    // visible, so use the pre-image of a's principal point instead.
    let mut hmg = Homography(m / m.norm());
    let probe = Pixel::new(a.k[(0, 2)], a.k[(1, 2)]);
    if let Some(w) = a.back_project_ideal_to_plane(&probe, h) {
        let q = hmg.0 * Vector3::new(probe.x, probe.y, 1.0);
        let in_front_b = b.depth(&w) > 0.0;
        if (q.z > 0.0) != in_front_b {
            hmg = Homography(-hmg.0);
        }
    }
    Ok(hmg)
}

/// Options of the robust fit.
#[derive(Clone, Copy, Debug)]
pub struct RansacOptions {
    /// Inlier tolerance on the transfer error ||H src - dst|| in pixels.
    pub threshold_px: f64,
    /// Desired probability of drawing at least one all-inlier sample.
    pub confidence: f64,
    /// Upper bound on the number of 4-point samples drawn.
    pub max_iterations: usize,
    /// Seed of the sampler: the fit is deterministic.
    pub seed: u64,
}

impl RansacOptions {
    /// The defaults (confidence 0.999, at most 5000 samples, fixed seed) with
    /// an inlier tolerance in pixels.
    pub fn with_threshold(threshold_px: f64) -> Self {
        Self { threshold_px, confidence: 0.999, max_iterations: 5000, seed: 0x5EED }
    }
}

/// The result of a robust fit.
#[derive(Clone, Debug)]
pub struct HomographyFit {
    /// The final model, `dst ~ H src`.
    pub homography: Homography,
    /// Per correspondence: inlier of the final model.
    pub inliers: Vec<bool>,
    /// Number of `true` entries of `inliers`.
    pub inlier_count: usize,
}

/// Fits a homography `dst ~ H src` to correspondences with outliers: RANSAC
/// over 4-point samples with a Hartley-normalised DLT, then a least-squares
/// (normalised DLT) refit on the inliers, repeated until the inlier set is
/// stable.
pub fn find_homography(src: &[Pixel], dst: &[Pixel], ransac_px: f64) -> Result<HomographyFit, GeometryError> {
    find_homography_with(src, dst, RansacOptions::with_threshold(ransac_px))
}

/// [`find_homography`] with all options.
pub fn find_homography_with(
    src: &[Pixel],
    dst: &[Pixel],
    opts: RansacOptions,
) -> Result<HomographyFit, GeometryError> {
    if src.len() != dst.len() {
        return Err(GeometryError::Degenerate(format!(
            "{} source points but {} destination points",
            src.len(),
            dst.len()
        )));
    }
    if src.len() < 4 {
        return Err(GeometryError::Degenerate(format!("{} correspondences; a homography needs at least 4", src.len())));
    }
    if src.iter().chain(dst).any(|p| !p.x.is_finite() || !p.y.is_finite()) {
        return Err(GeometryError::NonFinite("a correspondence has a NaN or infinite coordinate".into()));
    }
    if !(opts.threshold_px.is_finite() && opts.threshold_px > 0.0) {
        return Err(GeometryError::Degenerate(format!("RANSAC tolerance {} px must be positive", opts.threshold_px)));
    }
    let tn_src = Normaliser::of(src.iter())?;
    let tn_dst = Normaliser::of(dst.iter())?;
    if tn_src.is_collinear || tn_dst.is_collinear {
        return Err(GeometryError::Degenerate("the points are collinear".into()));
    }

    let n = src.len();
    let thr2 = opts.threshold_px * opts.threshold_px;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed);
    let mut best: Option<(Homography, usize)> = None;
    let mut needed = opts.max_iterations;
    let mut it = 0;
    while it < needed.min(opts.max_iterations) {
        it += 1;
        let idx = sample4(&mut rng, n);
        let s: [Pixel; 4] = idx.map(|i| src[i]);
        let d: [Pixel; 4] = idx.map(|i| dst[i]);
        if sample_degenerate(&s) || sample_degenerate(&d) {
            continue;
        }
        let Some(h) = dlt(s.iter().zip(d.iter()), &tn_src, &tn_dst) else { continue };
        let count = count_inliers(&h, src, dst, thr2);
        if best.as_ref().is_none_or(|b| count > b.1) {
            best = Some((h, count));
            let w = count as f64 / n as f64;
            needed = adaptive_iterations(w, opts.confidence);
        }
    }
    let (mut h, mut count) = best.ok_or_else(|| GeometryError::Degenerate("every 4-point sample was degenerate".into()))?;
    if count < 4 {
        return Err(GeometryError::Degenerate("no model with 4 or more inliers".into()));
    }
    // Least-squares refit on the inliers until the inlier set stops growing.
    let mut inliers = inlier_mask(&h, src, dst, thr2);
    for _ in 0..5 {
        let pairs = src.iter().zip(dst).zip(&inliers).filter(|(_, &k)| k).map(|(p, _)| p);
        let Some(refit) = dlt_par(pairs.map(|(a, b)| (*a, *b)).collect::<Vec<_>>(), &tn_src, &tn_dst) else { break };
        let new_inliers = inlier_mask(&refit, src, dst, thr2);
        let new_count = new_inliers.iter().filter(|&&k| k).count();
        if new_count < count {
            break;
        }
        let stable = new_inliers == inliers;
        h = refit;
        count = new_count;
        inliers = new_inliers;
        if stable {
            break;
        }
    }
    if h.0.iter().any(|v| !v.is_finite()) || h.0.determinant().abs() < 1e-15 * h.0.norm().powi(3) {
        return Err(GeometryError::Degenerate("the fitted homography is singular".into()));
    }
    Ok(HomographyFit { homography: h, inliers, inlier_count: count })
}

/// The least-squares homography `dst ~ H src` of weighted correspondences (a
/// Hartley-normalised DLT whose rows are scaled by the square root of each
/// weight): the refit step of iteratively re-weighted least squares. Entries
/// with weight 0 are ignored; at least 4 must have a positive weight.
pub fn fit_homography_weighted(src: &[Pixel], dst: &[Pixel], weights: &[f64]) -> Result<Homography, GeometryError> {
    if src.len() != dst.len() || src.len() != weights.len() {
        return Err(GeometryError::Degenerate(format!(
            "{} source points, {} destination points and {} weights",
            src.len(),
            dst.len(),
            weights.len()
        )));
    }
    if weights.iter().any(|w| !w.is_finite() || *w < 0.0) {
        return Err(GeometryError::NonFinite("a weight is negative, NaN or infinite".into()));
    }
    let used: Vec<usize> = (0..src.len()).filter(|&k| weights[k] > 0.0).collect();
    if used.len() < 4 {
        return Err(GeometryError::Degenerate(format!("{} weighted correspondences; a homography needs at least 4", used.len())));
    }
    if used.iter().any(|&k| !(src[k].x.is_finite() && src[k].y.is_finite() && dst[k].x.is_finite() && dst[k].y.is_finite())) {
        return Err(GeometryError::NonFinite("a correspondence has a NaN or infinite coordinate".into()));
    }
    let tn_src = Normaliser::of(used.iter().map(|&k| &src[k]))?;
    let tn_dst = Normaliser::of(used.iter().map(|&k| &dst[k]))?;
    if tn_src.is_collinear || tn_dst.is_collinear {
        return Err(GeometryError::Degenerate("the points are collinear".into()));
    }
    let mut ata = M9::zeros();
    for &k in &used {
        let (x, y) = tn_src.apply(&src[k]);
        let (u, v) = tn_dst.apply(&dst[k]);
        accumulate_weighted(&mut ata, (x, y), (u, v), weights[k]);
    }
    let h = solve_normal(ata, &tn_src, &tn_dst).ok_or_else(|| GeometryError::Degenerate("the weighted fit has no solution".into()))?;
    if h.0.iter().any(|v| !v.is_finite()) || h.0.determinant().abs() < 1e-15 * h.0.norm().powi(3) {
        return Err(GeometryError::Degenerate("the fitted homography is singular".into()));
    }
    Ok(h)
}

/// The homography through exactly four correspondences, `None` when three
/// points of either side are (nearly) collinear: the minimal sample of a
/// RANSAC search.
pub fn homography_from_4(src: &[Pixel; 4], dst: &[Pixel; 4]) -> Option<Homography> {
    if sample_degenerate(src) || sample_degenerate(dst) {
        return None;
    }
    let tn_src = Normaliser::of(src.iter()).ok()?;
    let tn_dst = Normaliser::of(dst.iter()).ok()?;
    dlt(src.iter().zip(dst.iter()), &tn_src, &tn_dst)
}

/// The paper's homography (docs/METHOD.md §1.2): every ground-grid point lifted to the
/// plane Z = h, projected into both cameras (kept only when in front of both
/// and inside both images), then fitted robustly with `ransac_px` tolerance.
/// With lens distortion the fit maps ideal pixels (docs/METHOD.md §0.1).
/// `grid` holds world points; their Z is replaced by `h`.
pub fn paper_homography(
    a: &Camera,
    b: &Camera,
    grid: &[WorldPoint],
    h: f64,
    ransac_px: f64,
) -> Result<HomographyFit, GeometryError> {
    let (src, dst): (Vec<Pixel>, Vec<Pixel>) = grid
        .par_iter()
        .filter_map(|g| {
            let w = WorldPoint::new(g.x, g.y, h);
            // Fitted on ideal pixels (a homography cannot model distortion),
            // kept when the pixels as given are inside both images.
            let (ia, ib) = (a.project_ideal(&w)?, b.project_ideal(&w)?);
            let visible = |c: &Camera, i: &Pixel| c.distort_pixel(i).is_some_and(|p| c.size.contains(&p));
            (visible(a, &ia) && visible(b, &ib)).then_some((ia, ib))
        })
        .unzip();
    if src.len() < 4 {
        return Err(GeometryError::Degenerate(format!(
            "only {} grid points at height {h} are visible in both views; the views do not overlap",
            src.len()
        )));
    }
    find_homography(&src, &dst, ransac_px)
}

/// The largest distance between the images of `h1` and `h2` over the pixels
/// of an image of size `size` (sampled every `step` pixels, borders included)
/// whose image under `reference` lies inside `target` — the region where a
/// homography between two views is used. Returns 0 when no pixel qualifies.
pub fn max_transfer_difference(
    h1: &Homography,
    h2: &Homography,
    reference: &Homography,
    size: ImageSize,
    target: ImageSize,
    step: u32,
) -> f64 {
    let xs: Vec<f64> = axis(size.width, step);
    let ys: Vec<f64> = axis(size.height, step);
    ys.par_iter()
        .map(|&y| {
            let mut worst = 0.0f64;
            for &x in &xs {
                let p = Pixel::new(x, y);
                let Some(r) = reference.apply_in_front(&p) else { continue };
                if !target.contains(&r) {
                    continue;
                }
                match (h1.apply(&p), h2.apply(&p)) {
                    (Some(a), Some(b)) => worst = worst.max((a - b).norm()),
                    _ => worst = f64::INFINITY,
                }
            }
            worst
        })
        .reduce(|| 0.0, f64::max)
}

fn axis(n: u32, step: u32) -> Vec<f64> {
    let mut v: Vec<f64> = (0..n).step_by(step.max(1) as usize).map(|i| i as f64).collect();
    if v.last() != Some(&((n - 1) as f64)) {
        v.push((n - 1) as f64);
    }
    v
}

/// Hartley's normalisation: translate the centroid to the origin and scale
/// the mean distance to sqrt(2).
struct Normaliser {
    t: Matrix3<f64>,
    is_collinear: bool,
}

impl Normaliser {
    fn of<'a>(pts: impl Iterator<Item = &'a Pixel> + Clone) -> Result<Self, GeometryError> {
        let n = pts.clone().count() as f64;
        let (sx, sy) = pts.clone().fold((0.0, 0.0), |(x, y), p| (x + p.x, y + p.y));
        let (cx, cy) = (sx / n, sy / n);
        let mut mean_d = 0.0;
        let (mut cxx, mut cxy, mut cyy) = (0.0, 0.0, 0.0);
        for p in pts {
            let (dx, dy) = (p.x - cx, p.y - cy);
            mean_d += (dx * dx + dy * dy).sqrt();
            cxx += dx * dx;
            cxy += dx * dy;
            cyy += dy * dy;
        }
        mean_d /= n;
        if mean_d < 1e-12 {
            return Err(GeometryError::Degenerate("all points coincide".into()));
        }
        let s = std::f64::consts::SQRT_2 / mean_d;
        // Collinear when the scatter matrix has (relatively) no second direction.
        let (a, b, c) = (cxx / n, cxy / n, cyy / n);
        let tr = a + c;
        let det = a * c - b * b;
        let lmin = 0.5 * (tr - (tr * tr - 4.0 * det).max(0.0).sqrt());
        let is_collinear = lmin <= 1e-10 * tr;
        Ok(Self { t: Matrix3::new(s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0), is_collinear })
    }
    fn apply(&self, p: &Pixel) -> (f64, f64) {
        (self.t[(0, 0)] * p.x + self.t[(0, 2)], self.t[(1, 1)] * p.y + self.t[(1, 2)])
    }
}

type M9 = SMatrix<f64, 9, 9>;

/// Adds the two DLT rows of one correspondence to the normal matrix A^T A.
fn accumulate(ata: &mut M9, (x, y): (f64, f64), (u, v): (f64, f64)) {
    accumulate_weighted(ata, (x, y), (u, v), 1.0);
}

/// [`accumulate`] with both rows scaled by sqrt(w) (their products by w).
fn accumulate_weighted(ata: &mut M9, (x, y): (f64, f64), (u, v): (f64, f64), w: f64) {
    let r1 = [x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u];
    let r2 = [0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y, -v];
    for i in 0..9 {
        for j in i..9 {
            ata[(i, j)] += w * (r1[i] * r1[j] + r2[i] * r2[j]);
        }
    }
}

fn solve_normal(mut ata: M9, tn_src: &Normaliser, tn_dst: &Normaliser) -> Option<Homography> {
    for i in 0..9 {
        for j in 0..i {
            ata[(i, j)] = ata[(j, i)];
        }
    }
    let eig = SymmetricEigen::new(ata);
    let (k, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = eig.eigenvectors.column(k);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let m = tn_dst.t.try_inverse()? * hn * tn_src.t;
    if m.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some(Homography::normalised(m))
}

fn dlt<'a>(
    pairs: impl Iterator<Item = (&'a Pixel, &'a Pixel)>,
    tn_src: &Normaliser,
    tn_dst: &Normaliser,
) -> Option<Homography> {
    let mut ata = M9::zeros();
    for (s, d) in pairs {
        accumulate(&mut ata, tn_src.apply(s), tn_dst.apply(d));
    }
    solve_normal(ata, tn_src, tn_dst)
}

fn dlt_par(pairs: Vec<(Pixel, Pixel)>, tn_src: &Normaliser, tn_dst: &Normaliser) -> Option<Homography> {
    if pairs.len() < 4 {
        return None;
    }
    // Chunks are summed in a fixed order: a parallel tree reduction would
    // depend on scheduling and make the fit differ in the last bits from run
    // to run (the correspondence cache keys on the pair's geometry).
    let partial: Vec<M9> = pairs
        .par_chunks(4096)
        .map(|chunk| {
            let mut m = M9::zeros();
            for (s, d) in chunk {
                accumulate(&mut m, tn_src.apply(s), tn_dst.apply(d));
            }
            m
        })
        .collect();
    let ata = partial.into_iter().fold(M9::zeros(), |a, b| a + b);
    solve_normal(ata, tn_src, tn_dst)
}

fn transfer_error2(h: &Homography, s: &Pixel, d: &Pixel) -> f64 {
    match h.apply(s) {
        Some(q) => (q - d).norm_squared(),
        None => f64::INFINITY,
    }
}

fn count_inliers(h: &Homography, src: &[Pixel], dst: &[Pixel], thr2: f64) -> usize {
    src.par_iter().zip(dst.par_iter()).filter(|(s, d)| transfer_error2(h, s, d) < thr2).count()
}

fn inlier_mask(h: &Homography, src: &[Pixel], dst: &[Pixel], thr2: f64) -> Vec<bool> {
    src.par_iter().zip(dst.par_iter()).map(|(s, d)| transfer_error2(h, s, d) < thr2).collect()
}

fn sample4(rng: &mut impl Rng, n: usize) -> [usize; 4] {
    let mut idx = [0usize; 4];
    let mut k = 0;
    while k < 4 {
        let i = rng.random_range(0..n);
        if !idx[..k].contains(&i) {
            idx[k] = i;
            k += 1;
        }
    }
    idx
}

/// A 4-point sample is degenerate when any three of its points are (nearly)
/// collinear.
fn sample_degenerate(p: &[Pixel; 4]) -> bool {
    const TRIPLES: [[usize; 3]; 4] = [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]];
    TRIPLES.iter().any(|t| {
        let (a, b, c) = (p[t[0]], p[t[1]], p[t[2]]);
        let cross = (b - a).perp(&(c - a)).abs();
        let scale = (b - a).norm() * (c - a).norm();
        cross <= 1e-6 * scale.max(1e-12)
    })
}

fn adaptive_iterations(inlier_ratio: f64, confidence: f64) -> usize {
    let w4 = inlier_ratio.powi(4);
    if w4 >= 1.0 - 1e-12 {
        return 1;
    }
    if w4 <= 1e-12 {
        return usize::MAX;
    }
    ((1.0 - confidence).ln() / (1.0 - w4).ln()).ceil().max(1.0) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> Homography {
        Homography::normalised(Matrix3::new(1.2, 0.1, 30.0, -0.05, 0.9, 12.0, 1e-4, -2e-4, 1.0))
    }

    #[test]
    fn weighted_fit_ignores_zero_weights_and_minimal_sample_is_exact() {
        let h = truth();
        let src: Vec<Pixel> = (0..30).map(|k| Pixel::new((k % 6) as f64 * 90.0, (k / 6) as f64 * 70.0 + (k % 3) as f64)).collect();
        let mut dst: Vec<Pixel> = src.iter().map(|p| h.apply(p).unwrap()).collect();
        let mut w = vec![1.0; src.len()];
        // Gross outliers with weight 0 do not move the fit.
        for k in [3, 11, 17] {
            dst[k].x += 500.0;
            w[k] = 0.0;
        }
        let fit = fit_homography_weighted(&src, &dst, &w).unwrap();
        for p in &src {
            assert!((fit.apply(p).unwrap() - h.apply(p).unwrap()).norm() < 1e-6);
        }
        w[3] = 1.0;
        let off = fit_homography_weighted(&src, &dst, &w).unwrap();
        assert!((off.apply(&src[3]).unwrap() - h.apply(&src[3]).unwrap()).norm() > 1.0, "weight 1 counts");
        assert!(fit_homography_weighted(&src[..3], &dst[..3], &w[..3]).is_err());
        assert!(fit_homography_weighted(&src, &dst, &vec![-1.0; 30]).is_err());
        let s4 = [src[0], src[5], src[24], src[29]];
        let d4 = s4.map(|p| h.apply(&p).unwrap());
        let m = homography_from_4(&s4, &d4).unwrap();
        assert!((m.apply(&src[13]).unwrap() - h.apply(&src[13]).unwrap()).norm() < 1e-6);
        assert!(homography_from_4(&[src[0], src[1], src[2], src[29]], &d4).is_none(), "collinear sample");
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let h = truth();
        let p = Pixel::new(300.0, 200.0);
        let j = h.jacobian(&p).unwrap();
        let e = 1e-4;
        let dx = (h.apply(&Pixel::new(p.x + e, p.y)).unwrap() - h.apply(&Pixel::new(p.x - e, p.y)).unwrap()) / (2.0 * e);
        let dy = (h.apply(&Pixel::new(p.x, p.y + e)).unwrap() - h.apply(&Pixel::new(p.x, p.y - e)).unwrap()) / (2.0 * e);
        assert!((j[(0, 0)] - dx.x).abs() < 1e-6 && (j[(1, 0)] - dx.y).abs() < 1e-6);
        assert!((j[(0, 1)] - dy.x).abs() < 1e-6 && (j[(1, 1)] - dy.y).abs() < 1e-6);
    }

    #[test]
    fn exact_fit_recovers_homography() {
        let h = truth();
        let src: Vec<Pixel> = (0..200).map(|i| Pixel::new((i * 37 % 640) as f64, (i * 91 % 480) as f64)).collect();
        let dst: Vec<Pixel> = src.iter().map(|p| h.apply(p).unwrap()).collect();
        let fit = find_homography(&src, &dst, 1.0).unwrap();
        assert_eq!(fit.inlier_count, 200);
        let err = (fit.homography.0 - h.0).norm();
        assert!(err < 1e-8, "{err}");
    }

    #[test]
    fn the_fit_is_bit_identical_from_run_to_run() {
        let h = truth();
        let src: Vec<Pixel> = (0..50_000).map(|i| Pixel::new((i * 37 % 640) as f64 + 0.25, (i * 91 % 480) as f64)).collect();
        let dst: Vec<Pixel> = src.iter().map(|p| h.apply(p).unwrap()).collect();
        let first = find_homography(&src, &dst, 1.0).unwrap().homography;
        for _ in 0..5 {
            assert_eq!(find_homography(&src, &dst, 1.0).unwrap().homography, first);
        }
    }

    #[test]
    fn collinear_points_are_rejected() {
        let src: Vec<Pixel> = (0..50).map(|i| Pixel::new(i as f64, 2.0 * i as f64 + 1.0)).collect();
        let dst = src.clone();
        let e = find_homography(&src, &dst, 3.0).unwrap_err();
        assert!(e.to_string().contains("collinear"), "{e}");
        let e = find_homography(&src[..3], &dst[..3], 3.0).unwrap_err();
        assert!(e.to_string().contains("at least 4"), "{e}");
        let mut bad = src.clone();
        bad[0].x = f64::NAN;
        assert!(matches!(find_homography(&bad, &dst, 3.0), Err(GeometryError::NonFinite(_))));
    }

    #[test]
    fn adaptive_iterations_behave() {
        assert_eq!(adaptive_iterations(1.0, 0.999), 1);
        assert!(adaptive_iterations(0.5, 0.999) > 50);
    }
}
