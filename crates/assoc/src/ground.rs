//! The ground-plane affinity that models its own uncertainty (docs/METHOD.md
//! §6.1, "Robust geometry"): a person's foot point (the bottom-centre of the box) is
//! carried from view a to view b by the pair's ground homography `H` (plane
//! Z = 0, from the calibration or refined from the data), and the transfer
//! error is judged against the uncertainty of both feet carried into the same
//! view:
//!
//! `d²_ab = eᵀ (J Σ_a Jᵀ + Σ_b)⁻¹ e`, `e = H f_a − f_b`, `J = ∂H/∂f_a`,
//!
//! with `Σ_v = (σ_angle,v² + (κ h_v)²) I` in view v's pixels: `σ_angle = focal ×
//! angle` is a ray-direction error (a calibration rotation error moves every
//! pixel by about that much) and `κ h_v` an error proportional to the
//! person's image height `h_v` (foot placement inside the box, body width, a
//! shifted camera centre: all fixed on the ground, so they shrink with
//! distance in the image). The Jacobian makes a far person in a (small box,
//! large ground error per pixel) tolerant in b where the same person is near.
//! `d² = (d²_ab + d²_ba) / 2` keeps the measure symmetric, and the
//! Gaussian's log-determinant (relative to the receiving foot's own variance)
//! is added so that inflating the transferred uncertainty is not free.
//!
//! The assignment score is the log-likelihood ratio of a Gaussian error
//! against a constant-density alternative, `s = (g² − d²) / 2`: positive inside
//! the gate `g` (in standard deviations), so an assignment that may leave
//! boxes unmatched ([`crate::assign_with_unmatched`]) takes a pair only when
//! it is more likely the same person than not.

use crate::AffinityMatrix;
use mvassoc_geometry::{Homography, Pixel, PixelBox};
use nalgebra::Matrix2;
use serde::Serialize;

/// The uncertainty model and gate of the ground affinity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GroundModel {
    /// Ray-direction uncertainty in degrees (calibration rotation error and
    /// foot placement), turned into pixels by each view's focal length.
    pub angle_deg: f64,
    /// Uncertainty proportional to the person's image height (a fraction of
    /// it): foot placement in the box, body size, camera-centre error.
    pub relative: f64,
    /// Gate in standard deviations: pairs farther apart are never taken.
    pub gate: f64,
}

impl Default for GroundModel {
    fn default() -> Self {
        Self { angle_deg: 0.25, relative: 0.08, gate: 3.0 }
    }
}

impl GroundModel {
    /// Rejects values the model cannot take (one line, naming the flag).
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            ("--ground-angle-deg", self.angle_deg, self.angle_deg >= 0.0 && self.angle_deg < 45.0),
            ("--ground-relative", self.relative, self.relative >= 0.0),
            ("--ground-gate", self.gate, self.gate > 0.0),
        ];
        for (name, v, ok) in checks {
            if !v.is_finite() || !ok {
                return Err(format!("{name} {v} is out of range"));
            }
        }
        if self.angle_deg == 0.0 && self.relative == 0.0 {
            return Err("--ground-angle-deg and --ground-relative are both 0: the model has no uncertainty".into());
        }
        Ok(())
    }

    /// The same model with every standard deviation multiplied by `k`.
    pub fn scaled(&self, k: f64) -> Self {
        Self { angle_deg: self.angle_deg * k, relative: self.relative * k, gate: self.gate }
    }
}

/// The foot points of one view's boxes at working resolution, with what the
/// uncertainty needs: the person's image height and the view's focal length.
/// The points are ideal (undistorted) pixels, as the homographies take them:
/// build them with [`Feet::seen_by`] from boxes in the images as given.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Feet {
    /// Bottom-centre of each box.
    pub points: Vec<Pixel>,
    /// Height of each box, pixels.
    pub heights: Vec<f64>,
    /// Focal length of the view, pixels (mean of fx and fy).
    pub focal: f64,
}

impl Feet {
    /// The feet of `boxes` seen by a camera of focal length `focal` (pixels).
    pub fn of(boxes: &[PixelBox], focal: f64) -> Self {
        Self {
            points: boxes.iter().map(|b| b.bottom_centre()).collect(),
            heights: boxes.iter().map(|b| (b.ymax - b.ymin).max(1.0)).collect(),
            focal,
        }
    }
    /// The feet of `boxes` (pixels as given) seen by `cam`, in ideal pixels
    /// (undistorted, docs/METHOD.md §0.1: the ground homographies map ideal
    /// pixels), with the camera's focal length. Equal to [`Feet::of`] for a
    /// camera without distortion.
    pub fn seen_by(cam: &mvassoc_geometry::Camera, boxes: &[PixelBox]) -> Self {
        let mut feet = Self::of(boxes, 0.5 * (cam.k[(0, 0)] + cam.k[(1, 1)]));
        if cam.is_distorted() {
            for p in &mut feet.points {
                *p = cam.undistort_pixel(p);
            }
        }
        feet
    }
    /// Number of feet.
    pub fn len(&self) -> usize {
        self.points.len()
    }
    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    /// Variance (per axis) of foot `i` under `m`, pixels².
    pub fn variance(&self, i: usize, m: &GroundModel) -> f64 {
        let a = self.focal * m.angle_deg.to_radians();
        let r = m.relative * self.heights[i];
        a * a + r * r
    }
}

/// A ground homography from view a to view b and its inverse, oriented so
/// that feet in front of both cameras map with a positive last coordinate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundTransfer {
    /// Pixels of a to pixels of b for the ground plane.
    pub h_ab: Homography,
    /// Its inverse.
    pub h_ba: Homography,
}

impl GroundTransfer {
    /// From a homography a → b; `None` when it is singular. The sign of `H`
    /// is free; it is chosen so that most of `hint` (feet of view a) map with
    /// w > 0, which [`Homography::apply_in_front`] then requires.
    pub fn new(h_ab: Homography, hint: &[Pixel]) -> Option<Self> {
        let positive = |h: &Homography, pts: &[Pixel]| {
            pts.iter().filter(|p| (h.0 * nalgebra::Vector3::new(p.x, p.y, 1.0)).z > 0.0).count()
        };
        let mut h = h_ab;
        if !hint.is_empty() && positive(&h, hint) * 2 < hint.len() {
            h = Homography(-h.0);
        }
        let inv = h.0.try_inverse()?;
        if inv.iter().any(|v| !v.is_finite()) {
            return None;
        }
        Some(Self { h_ab: h, h_ba: Homography(inv) })
    }

    /// The cost `d²` of pairing foot `i` of a with foot `j` of b: the mean
    /// over both directions of the squared Mahalanobis distance plus the
    /// log-determinant of the transferred covariance relative to the
    /// receiving foot's own (`ln det S / v²`, ≥ 0). That second term is the
    /// Gaussian's normalisation: without it a homography that inflates the
    /// transferred uncertainty would look better the more it inflates.
    /// Infinite where a foot maps behind the other camera or to infinity.
    pub fn d2(&self, fa: &Feet, i: usize, fb: &Feet, j: usize, m: &GroundModel) -> f64 {
        let (maha, logdet) = self.terms(fa, i, fb, j, m);
        maha + logdet
    }

    /// The two parts of [`Self::d2`]: the mean squared Mahalanobis distance
    /// and the mean log-determinant term (left at 0 when the Mahalanobis part
    /// alone is more than 16 beyond `g²`: nothing that uses `d²` tells such
    /// pairs apart).
    pub fn terms(&self, fa: &Feet, i: usize, fb: &Feet, j: usize, m: &GroundModel) -> (f64, f64) {
        let ca = carry(&self.h_ab, &fa.points[i]);
        let cb = carry(&self.h_ba, &fb.points[j]);
        terms_of(ca.as_ref(), cb.as_ref(), fa, i, fb, j, m)
    }

    /// Both views' feet carried into the other view, once per frame: what
    /// [`Self::terms`] computes for each foot again for every partner (a
    /// frame's n_a x n_b pairs need only n_a + n_b homography applications
    /// and Jacobians; the pairs' terms are then the same to the bit).
    pub fn carry(&self, fa: &Feet, fb: &Feet) -> CarriedFeet {
        CarriedFeet {
            ab: fa.points.iter().map(|p| carry(&self.h_ab, p)).collect(),
            ba: fb.points.iter().map(|p| carry(&self.h_ba, p)).collect(),
        }
    }

    /// [`Self::terms`] from the feet [`Self::carry`] carried.
    pub fn terms_carried(&self, c: &CarriedFeet, fa: &Feet, i: usize, fb: &Feet, j: usize, m: &GroundModel) -> (f64, f64) {
        terms_of(c.ab[i].as_ref(), c.ba[j].as_ref(), fa, i, fb, j, m)
    }

    /// [`Self::d2`] from the feet [`Self::carry`] carried.
    pub fn d2_carried(&self, c: &CarriedFeet, fa: &Feet, i: usize, fb: &Feet, j: usize, m: &GroundModel) -> f64 {
        let (maha, logdet) = self.terms_carried(c, fa, i, fb, j, m);
        maha + logdet
    }

    /// `d²` for every pair of boxes of one frame, row-major `n_a x n_b`.
    pub fn d2_matrix(&self, fa: &Feet, fb: &Feet, m: &GroundModel) -> Vec<f64> {
        let c = self.carry(fa, fb);
        let mut out = Vec::with_capacity(fa.len() * fb.len());
        for i in 0..fa.len() {
            for j in 0..fb.len() {
                out.push(self.d2_carried(&c, fa, i, fb, j, m));
            }
        }
        out
    }

    /// The transfer error `|H f_a − f_b|` in pixels of b (infinite when `f_a`
    /// maps behind camera b).
    pub fn transfer_px(&self, pa: &Pixel, pb: &Pixel) -> f64 {
        self.h_ab.apply_in_front(pa).map_or(f64::INFINITY, |q| (q - pb).norm())
    }
}

/// One view's feet carried into the other by a [`GroundTransfer`]: each
/// foot's image and `J Jᵀ` there (`None` where it maps behind the camera or
/// to infinity), both ways.
#[derive(Clone, Debug, PartialEq)]
pub struct CarriedFeet {
    ab: Vec<Option<Carried>>,
    ba: Vec<Option<Carried>>,
}

/// A foot's image under a homography and `J Jᵀ` of the mapping there.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Carried {
    image: Pixel,
    jjt: Matrix2<f64>,
}

fn carry(h: &Homography, p: &Pixel) -> Option<Carried> {
    let image = h.apply_in_front(p)?;
    let j = h.jacobian(p)?;
    Some(Carried { image, jjt: j * j.transpose() })
}

/// [`GroundTransfer::terms`] of foot `i` of a and `j` of b, carried.
fn terms_of(ca: Option<&Carried>, cb: Option<&Carried>, fa: &Feet, i: usize, fb: &Feet, j: usize, m: &GroundModel) -> (f64, f64) {
    let (va, vb) = (fa.variance(i, m), fb.variance(j, m));
    let (m_ab, r_ab) = one_way(ca, va, &fb.points[j], vb);
    let (m_ba, r_ba) = one_way(cb, vb, &fa.points[i], va);
    let maha = 0.5 * (m_ab + m_ba);
    // The logarithms are most of the cost of a frame's pairs, and a pair
    // this far outside the gate is decided without them: every use of d²
    // compares it with at most g² + 12.5 (fused's evidence bound and the
    // clustering floor) or clips its score at 0, and d² ≥ the Mahalanobis part.
    if maha > m.gate * m.gate + LOGDET_SKIP_MARGIN || !maha.is_finite() {
        return (maha, if maha.is_finite() { 0.0 } else { f64::INFINITY });
    }
    (maha, 0.5 * (r_ab.ln().max(0.0) + r_ba.ln().max(0.0)))
}

/// How far beyond the gate's `g²` the Mahalanobis part of `d²` may be before
/// [`GroundTransfer::terms`] leaves out the log-determinant (which is ≥ 0).
const LOGDET_SKIP_MARGIN: f64 = 16.0;

/// For the transfer of a foot (variance `va` per axis), carried by `h`, onto
/// `q` (variance `vb`): `eᵀ S⁻¹ e` and `det S / vb²` (whose logarithm is the
/// log-determinant term) with `S = J va Jᵀ + vb I`.
fn one_way(c: Option<&Carried>, va: f64, q: &Pixel, vb: f64) -> (f64, f64) {
    const NONE: (f64, f64) = (f64::INFINITY, f64::INFINITY);
    let Some(c) = c else { return NONE };
    let s: Matrix2<f64> = c.jjt * va + Matrix2::identity() * vb;
    let e = c.image - q;
    // Closed-form 2x2 inverse: s is symmetric positive definite when vb > 0.
    let det = s[(0, 0)] * s[(1, 1)] - s[(0, 1)] * s[(1, 0)];
    if det.is_nan() || det <= 0.0 || det.is_infinite() {
        return NONE;
    }
    let maha = (s[(1, 1)] * e.x * e.x - (s[(0, 1)] + s[(1, 0)]) * e.x * e.y + s[(0, 0)] * e.y * e.y) / det;
    (maha, det / (vb * vb))
}

/// The assignment score of a pair at distance `d²` under gate `g`:
/// `(g² − d²) / 2`, the log-likelihood ratio "same person" against "not".
pub fn score(d2: f64, gate: f64) -> f64 {
    if d2.is_finite() {
        0.5 * (gate * gate - d2)
    } else {
        f64::NEG_INFINITY
    }
}

/// The affinity `exp(−d² / 2)` in (0, 1] of a distance matrix (what figures
/// and products with other affinities use).
pub fn affinity(n_a: usize, n_b: usize, d2: &[f64]) -> AffinityMatrix {
    AffinityMatrix::from_row_major(n_a, n_b, d2.iter().map(|d| if d.is_finite() { (-0.5 * d).exp() } else { 0.0 }).collect())
}

/// The assignment scores of a distance matrix (finite: non-finite distances
/// become a score far below any gate, so they are never taken).
pub fn scores(n_a: usize, n_b: usize, d2: &[f64], gate: f64) -> AffinityMatrix {
    AffinityMatrix::from_row_major(n_a, n_b, d2.iter().map(|&d| score(d, gate).max(-1e6)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mvassoc_geometry::{plane_homography, Camera, ImageSize, WorldPoint};
    use nalgebra::Matrix3;

    fn cams() -> (Camera, Camera) {
        let k = Matrix3::new(1000.0, 0.0, 640.0, 0.0, 1000.0, 360.0, 0.0, 0.0, 1.0);
        let size = ImageSize::new(1280, 720);
        let a = Camera::look_at(k, WorldPoint::new(0.0, -600.0, 400.0), WorldPoint::new(0.0, 600.0, 0.0), size).unwrap();
        let b = Camera::look_at(k, WorldPoint::new(1500.0, 600.0, 400.0), WorldPoint::new(0.0, 600.0, 0.0), size).unwrap();
        (a, b)
    }

    /// A person standing at `x` (height 170) as a box in `cam`.
    fn person(cam: &Camera, x: WorldPoint) -> PixelBox {
        let f = cam.project(&x).unwrap();
        let top = cam.project(&WorldPoint::new(x.x, x.y, 170.0)).unwrap();
        let h = f.y - top.y;
        PixelBox { xmin: f.x - 0.2 * h, xmax: f.x + 0.2 * h, ymin: top.y, ymax: f.y }
    }

    #[test]
    fn same_foot_has_zero_distance_and_far_people_are_more_tolerant_in_pixels() {
        let (a, b) = (cams().0, cams().1);
        let h = plane_homography(&a, &b, 0.0).unwrap();
        let near = WorldPoint::new(0.0, 0.0, 0.0);
        let far = WorldPoint::new(0.0, 1500.0, 0.0);
        let boxes_a = [person(&a, near), person(&a, far)];
        let fa = Feet::of(&boxes_a, 1000.0);
        let gt = GroundTransfer::new(h, &fa.points).unwrap();
        let m = GroundModel::default();
        let fb = Feet::of(&[person(&b, near), person(&b, far)], 1000.0);
        assert!(gt.terms(&fa, 0, &fb, 0, &m).0 < 1e-9);
        assert!(gt.terms(&fa, 1, &fb, 1, &m).0 < 1e-9);
        assert!(gt.d2(&fa, 0, &fb, 1, &m) > 100.0, "different people far apart");
        // The same 10 px offset in b costs less for the far person (far from
        // a: big ground uncertainty) than for the near one.
        let shift = |p: &Feet| {
            let mut q = p.clone();
            for pt in &mut q.points {
                pt.x += 10.0;
            }
            q
        };
        let fb2 = shift(&fb);
        assert!(gt.terms(&fa, 1, &fb2, 1, &m).0 < gt.terms(&fa, 0, &fb2, 0, &m).0);
        // Symmetric under swapping the views.
        let back = GroundTransfer::new(gt.h_ba, &fb2.points).unwrap();
        assert!((gt.d2(&fa, 0, &fb2, 1, &m) - back.d2(&fb2, 1, &fa, 0, &m)).abs() < 1e-6 * (1.0 + gt.d2(&fa, 0, &fb2, 1, &m)));
    }

    #[test]
    fn distance_follows_the_model() {
        // Identity transfer, no angle term: d² = |e|² / (2 (κ h)²) per way.
        let gt = GroundTransfer::new(Homography(Matrix3::identity()), &[]).unwrap();
        let m = GroundModel { angle_deg: 0.0, relative: 0.1, gate: 3.0 };
        let fa = Feet { points: vec![Pixel::new(0.0, 0.0)], heights: vec![100.0], focal: 1000.0 };
        let fb = Feet { points: vec![Pixel::new(10.0, 0.0)], heights: vec![100.0], focal: 1000.0 };
        // S = 100 + 100 per axis; e = 10: Mahalanobis 100 / 200 = 0.5 each
        // way; ln(det S / vb²) = ln 4.
        let (maha, logdet) = gt.terms(&fa, 0, &fb, 0, &m);
        assert!((maha - 0.5).abs() < 1e-12 && (logdet - 4f64.ln()).abs() < 1e-12);
        assert!((gt.d2(&fa, 0, &fb, 0, &m) - 0.5 - 4f64.ln()).abs() < 1e-12);
        assert_eq!(score(0.5, 3.0), 4.25);
        assert_eq!(score(f64::INFINITY, 3.0), f64::NEG_INFINITY);
        assert!(GroundModel { angle_deg: 0.0, relative: 0.0, gate: 3.0 }.validate().is_err());
        assert!(GroundModel { gate: -1.0, ..Default::default() }.validate().is_err());
        assert!(GroundModel::default().validate().is_ok());
    }

    #[test]
    fn feet_behind_the_other_camera_never_match() {
        let (a, b) = cams();
        let h = plane_homography(&a, &b, 0.0).unwrap();
        // A ground point behind camera b (b looks towards -X from x = 1500).
        let behind = WorldPoint::new(2500.0, 600.0, 0.0);
        let pa = a.project(&behind).unwrap();
        let fa = Feet { points: vec![pa], heights: vec![50.0], focal: 1000.0 };
        let gt = GroundTransfer::new(h, &[a.project(&WorldPoint::new(0.0, 600.0, 0.0)).unwrap()]).unwrap();
        // Wherever H sends it, it is not a foot visible in b.
        let q = h.apply(&pa).unwrap();
        let fb = Feet { points: vec![q], heights: vec![50.0], focal: 1000.0 };
        assert!(gt.d2(&fa, 0, &fb, 0, &GroundModel::default()).is_infinite());
    }

    #[test]
    fn carried_feet_give_each_pair_the_same_terms_to_the_bit() {
        // 3 feet in a, 5 in b, a homography under which one foot of each
        // view maps behind the other camera (w < 0): every (i, j), both ways.
        let h = Homography(nalgebra::Matrix3::new(1.1, 0.05, 20.0, -0.02, 0.9, 15.0, 1e-4, 2e-4, 1.0));
        let boxes = |v: &[(f64, f64, f64)]| v.iter().map(|&(x, y, hgt)| PixelBox { xmin: x - 10.0, ymin: y - hgt, xmax: x + 10.0, ymax: y }).collect::<Vec<_>>();
        let fa = Feet::of(&boxes(&[(100.0, 400.0, 120.0), (-30000.0, 500.0, 40.0), (900.0, 700.0, 300.0)]), 1000.0);
        let fb = Feet::of(&boxes(&[(120.0, 380.0, 110.0), (600.0, 300.0, 60.0), (5.0, 9000.0, 50.0), (1000.0, 800.0, 200.0), (300.0, 450.0, 90.0)]), 1100.0);
        let gt = GroundTransfer::new(h, &[]).unwrap();
        let c = gt.carry(&fa, &fb);
        let m = GroundModel::default();
        let mut infinite = 0;
        for i in 0..fa.len() {
            for j in 0..fb.len() {
                let (x, y) = (gt.terms(&fa, i, &fb, j, &m), gt.terms_carried(&c, &fa, i, &fb, j, &m));
                assert_eq!((x.0.to_bits(), x.1.to_bits()), (y.0.to_bits(), y.1.to_bits()), "pair ({i}, {j})");
                assert_eq!(gt.d2(&fa, i, &fb, j, &m).to_bits(), gt.d2_carried(&c, &fa, i, &fb, j, &m).to_bits());
                infinite += x.0.is_infinite() as usize;
            }
        }
        assert!(infinite > 0 && infinite < fa.len() * fb.len(), "some pairs behind a camera, not all: {infinite}");
        let d = gt.d2_matrix(&fa, &fb, &m);
        assert_eq!(d[fb.len() + 3].to_bits(), gt.d2(&fa, 1, &fb, 3, &m).to_bits(), "row-major");
    }
}
