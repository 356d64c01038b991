//! The paper's correspondence-based affinities (docs/METHOD.md §1.5-§1.7): box
//! membership with the front-most rule, confidence refactoring by the
//! distance to the homography's prediction, and the Bayesian metric M4.
//! The multi-frame M5 sums the same masses along tracklets (`tracklets`).

use crate::AffinityMatrix;
use mvassoc_geometry::{Homography, Pixel, PixelBox};
use mvassoc_correspondence::Correspondence;

/// Marks "in no box" in [`BoxedMatches::box_a`] / [`BoxedMatches::box_b`].
pub const NONE: u16 = u16::MAX;

/// The box of `boxes` that contains `p`; when several do, the front-most one
/// (largest `ymax`: the person nearest the camera). Ties keep the first.
/// docs/METHOD.md §1.5. `p` is `[x, y]` in pixels (OpenCV convention), edges
/// count as inside; the result is a 0-based index into `boxes`.
pub fn front_most_box(p: [f32; 2], boxes: &[PixelBox]) -> Option<usize> {
    let (x, y) = (p[0] as f64, p[1] as f64);
    let mut best: Option<usize> = None;
    for (k, b) in boxes.iter().enumerate() {
        if b.contains(x, y) && best.is_none_or(|i| b.ymax > boxes[i].ymax) {
            best = Some(k);
        }
    }
    best
}

/// The correspondences of one frame of a pair, reduced to what the
/// affinities need: box of each end, confidence, squared distance to the
/// homography's prediction. Correspondences in no box on either side are
/// dropped: they carry no mass. Independent of theta, sigma and the metric,
/// so a sweep computes it once.
/// Serialisable (the live service checkpoints the frames of `fused`'s window);
/// `dist2` may be infinite, so a format with IEEE floats (CBOR), not JSON.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BoxedMatches {
    /// Number of boxes of view a in the frame.
    pub n_a: usize,
    /// Number of boxes of view b in the frame.
    pub n_b: usize,
    /// Per correspondence: the 0-based box of view a that holds p_a (front-most
    /// rule, docs/METHOD.md §1.5), or [`NONE`].
    pub box_a: Vec<u16>,
    /// Per correspondence: the 0-based box of view b that holds p_b, or [`NONE`].
    pub box_b: Vec<u16>,
    /// Per correspondence: the matcher's confidence c_k in [0, 1] (docs/METHOD.md §1.4).
    pub confidence: Vec<f32>,
    /// ||H_ab(p_a) - p_b||^2 in working pixels (infinite when H sends p_a to infinity).
    pub dist2: Vec<f32>,
}

impl BoxedMatches {
    /// Reduces one frame's correspondences against the boxes of view a and
    /// view b (working-resolution pixels, like the correspondences) and the
    /// plane homography `h_ab` of docs/METHOD.md §1.2 (a → b), which gives the
    /// distance of §1.6. Panics with `u16::MAX` boxes or more on a side.
    pub fn new(corrs: &[Correspondence], boxes_a: &[PixelBox], boxes_b: &[PixelBox], h_ab: &Homography) -> Self {
        Self::build(corrs, boxes_a, boxes_b, h_ab, None)
    }

    /// [`Self::new`] for cameras that may have lens distortion: boxes and
    /// correspondences are in the images as given, `h_ab` maps ideal pixels,
    /// so the distance of §1.6 is taken between the undistorted end points
    /// (docs/METHOD.md §0.1). Identical to [`Self::new`] without distortion.
    pub fn for_cameras(
        corrs: &[Correspondence],
        boxes_a: &[PixelBox],
        boxes_b: &[PixelBox],
        h_ab: &Homography,
        cam_a: &mvassoc_geometry::Camera,
        cam_b: &mvassoc_geometry::Camera,
    ) -> Self {
        let cams = (cam_a.is_distorted() || cam_b.is_distorted()).then_some((cam_a, cam_b));
        Self::build(corrs, boxes_a, boxes_b, h_ab, cams)
    }

    fn build(
        corrs: &[Correspondence],
        boxes_a: &[PixelBox],
        boxes_b: &[PixelBox],
        h_ab: &Homography,
        cams: Option<(&mvassoc_geometry::Camera, &mvassoc_geometry::Camera)>,
    ) -> Self {
        assert!(boxes_a.len() < NONE as usize && boxes_b.len() < NONE as usize, "too many boxes");
        let mut m = BoxedMatches { n_a: boxes_a.len(), n_b: boxes_b.len(), ..Default::default() };
        for c in corrs {
            // A matcher's non-finite output would become a NaN mass and break the assignment.
            if !(c.pa.iter().chain(&c.pb).all(|v| v.is_finite()) && c.confidence.is_finite()) {
                continue;
            }
            let ia = front_most_box(c.pa, boxes_a).map_or(NONE, |i| i as u16);
            let jb = front_most_box(c.pb, boxes_b).map_or(NONE, |j| j as u16);
            if ia == NONE && jb == NONE {
                continue;
            }
            let (pa, pb) = (Pixel::new(c.pa[0] as f64, c.pa[1] as f64), Pixel::new(c.pb[0] as f64, c.pb[1] as f64));
            let (pa, pb) = match cams {
                Some((ca, cb)) => (ca.undistort_pixel(&pa), cb.undistort_pixel(&pb)),
                None => (pa, pb),
            };
            let d2 = match h_ab.apply(&pa) {
                Some(q) => ((q.x - pb.x).powi(2) + (q.y - pb.y).powi(2)) as f32,
                None => f32::INFINITY,
            };
            m.box_a.push(ia);
            m.box_b.push(jb);
            m.confidence.push(c.confidence);
            m.dist2.push(d2);
        }
        m
    }

    /// Number of correspondences kept (those in a box on at least one side).
    pub fn len(&self) -> usize {
        self.confidence.len()
    }
    /// Whether no correspondence was kept.
    pub fn is_empty(&self) -> bool {
        self.confidence.is_empty()
    }

    /// The masses w_ij, W_i, W_j (docs/METHOD.md §1.7.1) for confidence
    /// threshold `theta` and distance coefficient `sigma` in working pixels
    /// (0 = no refactoring, docs/METHOD.md §1.6).
    pub fn masses(&self, theta: f64, sigma: f64) -> Masses {
        let mut m = Masses::zeros(self.n_a, self.n_b);
        self.add_masses(theta, sigma, &mut m, None, None);
        m
    }

    /// Adds this frame's masses into `into`, re-indexing boxes through
    /// `map_a` / `map_b` (box -> row/column of `into`, `None` = skip), as M5
    /// does along tracklets. Without maps, indices are kept.
    pub fn add_masses(
        &self,
        theta: f64,
        sigma: f64,
        into: &mut Masses,
        map_a: Option<&[Option<usize>]>,
        map_b: Option<&[Option<usize>]>,
    ) {
        let k = if sigma > 0.0 { 1.0 / (2.0 * sigma * sigma) } else { 0.0 };
        let remap = |idx: u16, map: Option<&[Option<usize>]>| -> Option<usize> {
            if idx == NONE {
                return None;
            }
            match map {
                Some(m) => m[idx as usize],
                None => Some(idx as usize),
            }
        };
        for n in 0..self.len() {
            let c = self.confidence[n] as f64;
            if c < theta {
                continue;
            }
            let c = if sigma > 0.0 { c * (-(self.dist2[n] as f64) * k).exp() } else { c };
            let i = remap(self.box_a[n], map_a);
            let j = remap(self.box_b[n], map_b);
            if let Some(i) = i {
                into.w_a[i] += c;
            }
            if let Some(j) = j {
                into.w_b[j] += c;
            }
            if let (Some(i), Some(j)) = (i, j) {
                into.w[i * into.n_b + j] += c;
            }
        }
    }
}

/// Correspondence masses between the boxes of two views (docs/METHOD.md §1.7).
#[derive(Clone, Debug, PartialEq)]
pub struct Masses {
    /// Number of boxes of view a (rows).
    pub n_a: usize,
    /// Number of boxes of view b (columns).
    pub n_b: usize,
    /// w_ij, row-major n_a x n_b.
    pub w: Vec<f64>,
    /// W_i: all mass with p_a in box i (whatever p_b's box).
    pub w_a: Vec<f64>,
    /// W_j: all mass with p_b in box j.
    pub w_b: Vec<f64>,
}

impl Masses {
    /// No mass anywhere, for `n_a` boxes of view a and `n_b` of view b.
    pub fn zeros(n_a: usize, n_b: usize) -> Self {
        Self { n_a, n_b, w: vec![0.0; n_a * n_b], w_a: vec![0.0; n_a], w_b: vec![0.0; n_b] }
    }
    /// w_ij: the mass between box `i` of view a and box `j` of view b (0-based).
    pub fn w(&self, i: usize, j: usize) -> f64 {
        self.w[i * self.n_b + j]
    }

    /// The Bayesian affinity (M4; M5 when the masses were summed over a
    /// window): P(j|i) = (w_ij + alpha/(n_b+1)) / (W_i + alpha),
    /// P(i|j) = (w_ij + alpha/(n_a+1)) / (W_j + alpha), A_ij = P(j|i) P(i|j)
    /// (docs/METHOD.md §1.7.2; M5: §1.7.3). `alpha` is the Dirichlet prior
    /// mass over "one of the boxes or none"; without any mass every entry is
    /// `1/((n_a+1)(n_b+1))`.
    ///
    /// # Example
    ///
    /// One box in view a, two in view b; all of box 0's mass (2.0) goes to
    /// box 0 of b, so that pair stands out against the prior.
    ///
    /// ```
    /// use mvassoc_assoc::bayes::Masses;
    ///
    /// let mut m = Masses::zeros(1, 2);
    /// m.w[0] = 2.0; // w_00
    /// m.w_a[0] = 2.0; // W_0 of view a
    /// m.w_b[0] = 2.0; // W_0 of view b
    /// let a = m.bayes_affinity(1.0);
    /// // P(0|0) = (2 + 1/3) / 3, P(0|0) the other way = (2 + 1/2) / 3.
    /// assert!((a.get(0, 0) - 7.0 / 9.0 * 5.0 / 6.0).abs() < 1e-12);
    /// // No joint mass: (1/3) / 3 * (1/2) / 1.
    /// assert!((a.get(0, 1) - 1.0 / 18.0).abs() < 1e-12);
    /// // Without any mass, only the prior: 1/((1+1)(2+1)).
    /// let prior = Masses::zeros(1, 2).bayes_affinity(1.0);
    /// assert!((prior.get(0, 1) - 1.0 / 6.0).abs() < 1e-12);
    /// ```
    pub fn bayes_affinity(&self, alpha: f64) -> AffinityMatrix {
        let (na, nb) = (self.n_a as f64, self.n_b as f64);
        AffinityMatrix::from_fn(self.n_a, self.n_b, |i, j| {
            let w = self.w(i, j);
            let p_j_given_i = (w + alpha / (nb + 1.0)) / (self.w_a[i] + alpha);
            let p_i_given_j = (w + alpha / (na + 1.0)) / (self.w_b[j] + alpha);
            p_j_given_i * p_i_given_j
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    fn bx(xmin: f64, ymin: f64, xmax: f64, ymax: f64) -> PixelBox {
        PixelBox { xmin, ymin, xmax, ymax }
    }
    fn corr(pa: [f32; 2], pb: [f32; 2], c: f32) -> Correspondence {
        Correspondence { pa, pb, confidence: c }
    }
    fn identity() -> Homography {
        Homography(Matrix3::identity())
    }

    #[test]
    fn front_most_box_wins() {
        // Box 1 is in front (its feet are lower in the image).
        let boxes = [bx(0.0, 0.0, 10.0, 50.0), bx(5.0, 10.0, 15.0, 60.0)];
        assert_eq!(front_most_box([7.0, 20.0], &boxes), Some(1));
        assert_eq!(front_most_box([2.0, 20.0], &boxes), Some(0));
        assert_eq!(front_most_box([20.0, 20.0], &boxes), None);
    }

    #[test]
    fn m4_by_hand() {
        // View a: boxes A0, A1. View b: boxes B0, B1.
        let ba = [bx(0.0, 0.0, 10.0, 10.0), bx(20.0, 0.0, 30.0, 10.0)];
        let bb = [bx(0.0, 0.0, 10.0, 10.0), bx(20.0, 0.0, 30.0, 10.0)];
        let corrs = [
            corr([1.0, 1.0], [1.0, 1.0], 0.9),   // A0-B0
            corr([2.0, 2.0], [2.0, 2.0], 0.5),   // A0-B0
            corr([3.0, 3.0], [25.0, 5.0], 0.2),  // A0-B1
            corr([25.0, 5.0], [50.0, 50.0], 0.4), // A1-none
            corr([50.0, 50.0], [22.0, 2.0], 0.3), // none-B1
            corr([60.0, 60.0], [70.0, 70.0], 1.0), // none-none: dropped
        ];
        let m = BoxedMatches::new(&corrs, &ba, &bb, &identity());
        assert_eq!(m.len(), 5);
        let s = m.masses(0.0, 0.0);
        assert!((s.w(0, 0) - 1.4).abs() < 1e-6 && (s.w(0, 1) - 0.2).abs() < 1e-6);
        assert_eq!((s.w(1, 0), s.w(1, 1)), (0.0, 0.0));
        assert!((s.w_a[0] - 1.6).abs() < 1e-6 && (s.w_a[1] - 0.4).abs() < 1e-6);
        assert!((s.w_b[0] - 1.4).abs() < 1e-6 && (s.w_b[1] - 0.5).abs() < 1e-6);
        let a = s.bayes_affinity(1.0);
        // P(B0|A0) = (1.4 + 1/3) / (1.6 + 1); P(A0|B0) = (1.4 + 1/3) / (1.4 + 1).
        let want = (1.4 + 1.0 / 3.0) / 2.6 * ((1.4 + 1.0 / 3.0) / 2.4);
        assert!((a.get(0, 0) - want).abs() < 1e-6, "{} vs {want}", a.get(0, 0));
        // A1-B1: no joint mass, only the prior.
        let want11 = (1.0 / 3.0) / 1.4 * ((1.0 / 3.0) / 1.5);
        assert!((a.get(1, 1) - want11).abs() < 1e-6);
        // theta drops low-confidence correspondences.
        let s = m.masses(0.45, 0.0);
        assert!((s.w(0, 1)).abs() < 1e-12 && (s.w_a[0] - 1.4).abs() < 1e-6 && s.w_b[1] == 0.0);
    }

    #[test]
    fn non_finite_correspondences_carry_no_mass() {
        let b = [bx(0.0, 0.0, 10.0, 10.0)];
        let corrs = [corr([f32::NAN, 1.0], [1.0, 1.0], 0.5), corr([1.0, 1.0], [1.0, f32::INFINITY], 0.5), corr([1.0, 1.0], [1.0, 1.0], f32::NAN), corr([1.0, 1.0], [1.0, 1.0], 0.5)];
        let m = BoxedMatches::new(&corrs, &b, &b, &identity());
        assert_eq!(m.len(), 1);
        assert!(m.masses(0.0, 10.0).bayes_affinity(1.0).as_slice().iter().all(|v| v.is_finite()));
    }

    #[test]
    fn refactoring_weights_by_distance_to_the_homography() {
        let ba = [bx(0.0, 0.0, 100.0, 100.0)];
        let bb = [bx(0.0, 0.0, 100.0, 100.0)];
        // H shifts by +10 px in x: the first lands exactly, the second is 10 px off.
        let h = Homography(Matrix3::new(1.0, 0.0, 10.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0));
        let corrs = [corr([10.0, 10.0], [20.0, 10.0], 0.8), corr([30.0, 30.0], [30.0, 30.0], 0.8)];
        let m = BoxedMatches::new(&corrs, &ba, &bb, &h);
        assert_eq!(m.dist2, vec![0.0, 100.0]);
        let s = m.masses(0.0, 10.0);
        let want = 0.8 + 0.8 * (-100.0f64 / 200.0).exp();
        assert!((s.w(0, 0) - want).abs() < 1e-6);
        // sigma = 0: no refactoring.
        assert!((m.masses(0.0, 0.0).w(0, 0) - 1.6).abs() < 1e-6);
    }
}
