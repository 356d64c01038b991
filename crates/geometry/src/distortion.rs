//! Lens distortion: OpenCV's five-coefficient model (docs/METHOD.md §0.1).
//!
//! On normalized image coordinates `(x, y) = (X / Z, Y / Z)` of the camera
//! frame, with `r² = x² + y²`:
//!
//! ```text
//! x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
//! y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y
//! ```
//!
//! exactly as `cv::projectPoints` computes it. The inverse ([`Distortion::undistort`])
//! has no closed form; it is solved by Newton's method to full double
//! precision (OpenCV's `cv::undistortPoints` stops after 5 fixed-point
//! iterations by default, which leaves errors of up to a few tenths of a pixel
//! near the corners of a strongly distorted image; the fixture test
//! `crates/geometry/tests/opencv_distortion.rs` measures both).
//!
//! The polynomial is only a lens model up to the radius where the distorted
//! radius stops growing with the true one ([`Distortion::max_radius2`]):
//! beyond it OpenCV folds points that are far outside the field of view back
//! into the image. [`crate::Camera::project`] gives no pixel there.

use crate::GeometryError;
use nalgebra::{Matrix2, Point2, Vector2};

/// OpenCV's distortion coefficients `(k1, k2, p1, p2, k3)`, in OpenCV's order.
/// The zero distortion ([`Distortion::NONE`]) is the pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Distortion {
    coeffs: [f64; 5],
    /// r² where `d r_d / d r` first reaches 0 (infinite when it never does).
    r2_limit: f64,
}

impl Default for Distortion {
    fn default() -> Self {
        Self::NONE
    }
}

/// Newton iterations of [`Distortion::undistort`] at most (it converges in 3–6
/// inside the image of any camera [`crate::Camera::with_distortion`] accepts).
const MAX_NEWTON: usize = 50;

/// The largest r² searched for the model's limit (r = 100: a ray 89.4° off axis).
const R2_SEARCH: f64 = 1e4;

impl Distortion {
    /// No distortion.
    pub const NONE: Distortion = Distortion { coeffs: [0.0; 5], r2_limit: f64::INFINITY };

    /// The model of `[k1, k2, p1, p2, k3]`; every coefficient must be finite.
    pub fn new(coeffs: [f64; 5]) -> Result<Self, GeometryError> {
        if coeffs.iter().any(|v| !v.is_finite()) {
            return Err(GeometryError::NonFinite(format!("distortion coefficients {coeffs:?}")));
        }
        if coeffs.iter().all(|&v| v == 0.0) {
            return Ok(Self::NONE);
        }
        Ok(Self { coeffs, r2_limit: radial_limit(coeffs[0], coeffs[1], coeffs[4]) })
    }

    /// `[k1, k2, p1, p2, k3]`.
    pub fn coefficients(&self) -> [f64; 5] {
        self.coeffs
    }

    /// Whether every coefficient is zero (the pinhole camera).
    pub fn is_zero(&self) -> bool {
        self.coeffs.iter().all(|&v| v == 0.0)
    }

    /// The squared normalized radius up to which the model is a lens (the
    /// distorted radius grows with the true one; radial terms); infinite when
    /// it does so everywhere.
    pub fn max_radius2(&self) -> f64 {
        self.r2_limit
    }

    fn radial(&self, r2: f64) -> (f64, f64) {
        let [k1, k2, _, _, k3] = self.coeffs;
        (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)), k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3))
    }

    /// Distorts normalized coordinates (OpenCV's `projectPoints` model, with
    /// no limit on the radius).
    pub fn distort(&self, p: Point2<f64>) -> Point2<f64> {
        if self.is_zero() {
            return p;
        }
        let [_, _, p1, p2, _] = self.coeffs;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let (l, _) = self.radial(r2);
        Point2::new(
            x * l + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * l + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// The Jacobian of [`Self::distort`] at `p`.
    fn jacobian(&self, p: Point2<f64>) -> Matrix2<f64> {
        let [_, _, p1, p2, _] = self.coeffs;
        let (x, y) = (p.x, p.y);
        let (l, dl) = self.radial(x * x + y * y);
        let cross = 2.0 * x * y * dl + 2.0 * p1 * x + 2.0 * p2 * y;
        Matrix2::new(
            l + 2.0 * x * x * dl + 2.0 * p1 * y + 6.0 * p2 * x,
            cross,
            cross,
            l + 2.0 * y * y * dl + 6.0 * p1 * y + 2.0 * p2 * x,
        )
    }

    /// The normalized coordinates that [`Self::distort`] sends to `d`, solved
    /// by damped Newton iterations to double precision; `None` when there is
    /// none within the model's limit ([`Self::max_radius2`]) — a point well
    /// outside the image.
    pub fn try_undistort(&self, d: Point2<f64>) -> Option<Point2<f64>> {
        if self.is_zero() {
            return Some(d);
        }
        if !(d.x.is_finite() && d.y.is_finite()) {
            return None;
        }
        let mut p = d;
        let mut res: Vector2<f64> = self.distort(p) - d;
        let tol = 1e-15 * (1.0 + d.coords.norm());
        for _ in 0..MAX_NEWTON {
            if res.norm() <= tol {
                break;
            }
            let step = self.jacobian(p).try_inverse()? * res;
            // Damp the step until the residual shrinks (and the point stays
            // on the lens side of the limit).
            let mut lambda = 1.0;
            loop {
                let q = p - step * lambda;
                let rq = self.distort(q) - d;
                if rq.norm() < res.norm() && q.coords.norm_squared() < self.r2_limit {
                    p = q;
                    res = rq;
                    break;
                }
                lambda *= 0.5;
                if lambda < 1e-6 {
                    return (res.norm() <= 1e-12 * (1.0 + d.coords.norm())).then_some(p);
                }
            }
        }
        (res.norm() <= 1e-12 * (1.0 + d.coords.norm()) && p.coords.norm_squared() < self.r2_limit).then_some(p)
    }

    /// [`Self::try_undistort`], continued outside the model's range: a point
    /// that has no undistorted position within the limit (far outside the
    /// image) keeps its direction and gets the radius the limit's scale gives
    /// it, so the map stays continuous and finite for finite input.
    pub fn undistort(&self, d: Point2<f64>) -> Point2<f64> {
        if let Some(p) = self.try_undistort(d) {
            return p;
        }
        if !(d.x.is_finite() && d.y.is_finite()) {
            return d;
        }
        let r2 = self.r2_limit.min(R2_SEARCH);
        let rd_max = r2.sqrt() * self.radial(r2).0.abs();
        if rd_max > 0.0 {
            d * (r2.sqrt() / rd_max)
        } else {
            d
        }
    }
}

/// The smallest r² > 0 where `d/dr [r (1 + k1 r² + k2 r⁴ + k3 r⁶)] = 1 + 3 k1 s
/// + 5 k2 s² + 7 k3 s³` (s = r²) reaches 0, or infinity below [`R2_SEARCH`].
fn radial_limit(k1: f64, k2: f64, k3: f64) -> f64 {
    let g = |s: f64| 1.0 + s * (3.0 * k1 + s * (5.0 * k2 + s * 7.0 * k3));
    // Geometric scan for a sign change, then bisection.
    let mut lo = 0.0;
    let mut hi = 1e-4;
    while hi <= R2_SEARCH {
        if g(hi) <= 0.0 {
            for _ in 0..100 {
                let mid = 0.5 * (lo + hi);
                if g(mid) <= 0.0 {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            return lo;
        }
        lo = hi;
        hi *= 1.05;
    }
    f64::INFINITY
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wildtrack_like() -> Distortion {
        Distortion::new([-0.26, 0.08, 0.0012, -0.0007, -0.01]).unwrap()
    }

    #[test]
    fn zero_is_the_identity() {
        let d = Distortion::new([0.0; 5]).unwrap();
        assert!(d.is_zero() && d == Distortion::NONE);
        let p = Point2::new(0.3, -0.7);
        assert_eq!(d.distort(p), p);
        assert_eq!(d.undistort(p), p);
        assert!(Distortion::new([f64::NAN, 0.0, 0.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn undistort_inverts_distort_to_double_precision() {
        for d in [wildtrack_like(), Distortion::new([-0.45, 0.2, 0.0, 0.0, -0.04]).unwrap(), Distortion::new([0.2, 0.05, -0.002, 0.003, 0.0]).unwrap()] {
            for &(x, y) in &[(0.0, 0.0), (0.5, 0.3), (-0.55, 0.31), (0.1, -0.6), (-0.6, -0.4)] {
                let p = Point2::new(x, y);
                let q = d.distort(p);
                let back = d.try_undistort(q).expect("inside the limit");
                assert!((back - p).norm() < 1e-12, "{d:?} {p} -> {q} -> {back}");
            }
        }
    }

    #[test]
    fn the_limit_is_where_the_radius_folds_back() {
        // k1 = -0.26 alone: d/dr r(1 + k1 r²) = 1 + 3 k1 r² = 0 at r² = 1 / 0.78.
        let d = Distortion::new([-0.26, 0.0, 0.0, 0.0, 0.0]).unwrap();
        assert!((d.max_radius2() - 1.0 / 0.78).abs() < 1e-9, "{}", d.max_radius2());
        assert_eq!(Distortion::new([0.1, 0.0, 0.0, 0.0, 0.0]).unwrap().max_radius2(), f64::INFINITY);
        // Beyond the largest distorted radius there is no undistorted point;
        // the continuation is finite and keeps the direction.
        let far = Point2::new(2.0, 0.0);
        assert!(d.try_undistort(far).is_none());
        let u = d.undistort(far);
        assert!(u.x > 1.0 && u.y == 0.0 && u.x.is_finite());
    }
}
