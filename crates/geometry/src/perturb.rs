//! The calibration-error model of docs/METHOD.md (real rigs): a perturbed
//! calibration keeps each camera's intrinsics and changes its pose — the
//! rotation turned by `δ` about a uniformly random axis, `R' = R(w) R` with
//! `|w| = δ`, and the camera centre `C = -Rᵀ t` moved by `τ` in a uniformly
//! random direction (`t' = -R' C'`).

use crate::camera::{rodrigues, Camera};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use std::fmt;
use std::str::FromStr;

/// How far a calibration is off: rotation in degrees, camera centre shift in
/// centimetres (converted to the dataset's unit where it is applied).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationError {
    /// Rotation error δ, degrees.
    pub rotation_deg: f64,
    /// Camera-centre error τ, centimetres.
    pub centre_cm: f64,
}

impl CalibrationError {
    /// No error: the exact calibration.
    pub const EXACT: CalibrationError = CalibrationError { rotation_deg: 0.0, centre_cm: 0.0 };

    /// Whether this is the exact calibration.
    pub fn is_exact(&self) -> bool {
        self.rotation_deg == 0.0 && self.centre_cm == 0.0
    }
}

impl fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}°, {} cm", self.rotation_deg, self.centre_cm)
    }
}

impl FromStr for CalibrationError {
    type Err = String;
    /// Parses `DEG,CM` (also `DEG:CM`, as in `--levels 0.25:5`), e.g. `0.25,5`.
    fn from_str(s: &str) -> Result<Self, String> {
        let parts: Vec<&str> = s.split([',', ':']).map(str::trim).collect();
        if parts.len() != 2 {
            return Err(format!("calibration error '{s}' is not two numbers DEG,CM (e.g. 0.25,5)"));
        }
        let num = |t: &str, what: &str| -> Result<f64, String> {
            let v: f64 = t.parse().map_err(|_| format!("calibration error '{s}': {what} '{t}' is not a number"))?;
            if !v.is_finite() || v < 0.0 {
                return Err(format!("calibration error '{s}': {what} {t} must be a finite number >= 0"));
            }
            Ok(v)
        };
        let rotation_deg = num(parts[0], "rotation (degrees)")?;
        let centre_cm = num(parts[1], "centre shift (cm)")?;
        if rotation_deg > 90.0 {
            return Err(format!("calibration error '{s}': a rotation error of {rotation_deg}° is more than 90°"));
        }
        Ok(Self { rotation_deg, centre_cm })
    }
}

/// A unit vector uniformly distributed on the sphere (z uniform in [-1, 1],
/// azimuth uniform: Archimedes' hat-box theorem).
fn random_unit(rng: &mut impl Rng) -> Vector3<f64> {
    let z: f64 = rng.random_range(-1.0..=1.0);
    let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    let r = (1.0 - z * z).max(0.0).sqrt();
    Vector3::new(r * phi.cos(), r * phi.sin(), z)
}

/// The camera with its pose perturbed by `rotation_rad` about a random axis
/// and its centre moved by `centre_shift` (world units) in a random
/// direction. Intrinsics and image size are kept.
pub fn perturb_camera(cam: &Camera, rotation_rad: f64, centre_shift: f64, rng: &mut impl Rng) -> Camera {
    let axis = random_unit(rng);
    let dir = random_unit(rng);
    let r = rodrigues(&(axis * rotation_rad)) * cam.r;
    let c = cam.centre().coords + dir * centre_shift;
    Camera { k: cam.k, r, t: -(r * c), size: cam.size, distortion: cam.distortion }
}

/// Every camera of a rig perturbed by `err` (centre shift converted with
/// `units_per_cm`), deterministically per `seed`: the same seed always gives
/// the same calibrations, and camera `c` draws from its own stream, so its
/// perturbation does not depend on how many cameras the rig has.
pub fn perturb_rig(cameras: &[Camera], err: CalibrationError, units_per_cm: f64, seed: u64) -> Vec<Camera> {
    cameras
        .iter()
        .enumerate()
        .map(|(c, cam)| {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(c as u64 + 1);
            perturb_camera(cam, err.rotation_deg.to_radians(), err.centre_cm * units_per_cm, &mut rng)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{ImageSize, WorldPoint};
    use nalgebra::Matrix3;

    fn cam() -> Camera {
        let k = Matrix3::new(1700.0, 0.0, 950.0, 0.0, 1700.0, 540.0, 0.0, 0.0, 1.0);
        Camera::from_rvec(k, Vector3::new(1.76, 0.47, -0.33), Vector3::new(-525.9, 45.4, 986.7), ImageSize::new(1920, 1080)).unwrap()
    }

    #[test]
    fn perturbation_has_exactly_the_asked_size() {
        let c = cam();
        for seed in 0..20 {
            let p = perturb_rig(&[c.clone(), c.clone()], CalibrationError { rotation_deg: 1.0, centre_cm: 20.0 }, 1.0, seed);
            for q in &p {
                // Rotation angle of R' R^T.
                let d = q.r * c.r.transpose();
                let angle = ((d.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
                assert!((angle - 1.0).abs() < 1e-9, "{angle}");
                assert!(((q.centre() - c.centre()).norm() - 20.0).abs() < 1e-9);
                assert_eq!(q.k, c.k);
                assert!(Camera::new(q.k, q.r, q.t, q.size).is_ok(), "still a rotation");
            }
            // Two cameras of one rig get different perturbations.
            assert!((p[0].r - p[1].r).norm() > 1e-6);
        }
    }

    #[test]
    fn deterministic_per_seed_and_exact_at_zero() {
        let c = vec![cam()];
        let e = CalibrationError { rotation_deg: 0.25, centre_cm: 5.0 };
        assert_eq!(perturb_rig(&c, e, 1.0, 3), perturb_rig(&c, e, 1.0, 3));
        assert_ne!(perturb_rig(&c, e, 1.0, 3), perturb_rig(&c, e, 1.0, 4));
        let same = perturb_rig(&c, CalibrationError::EXACT, 1.0, 3);
        let w = WorldPoint::new(100.0, 900.0, 0.0);
        assert!((same[0].project(&w).unwrap() - c[0].project(&w).unwrap()).norm() < 1e-9);
    }

    #[test]
    fn random_axes_cover_the_sphere() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mean: Vector3<f64> = (0..20000).map(|_| random_unit(&mut rng)).sum::<Vector3<f64>>() / 20000.0;
        assert!(mean.norm() < 0.03, "{mean}");
    }

    #[test]
    fn parses_levels() {
        assert_eq!("0.25,5".parse::<CalibrationError>(), Ok(CalibrationError { rotation_deg: 0.25, centre_cm: 5.0 }));
        assert_eq!("1:20".parse::<CalibrationError>().unwrap().centre_cm, 20.0);
        for bad in ["-1,5", "1", "a,b", "1,2,3", "1,nan", "100,0"] {
            assert!(bad.parse::<CalibrationError>().is_err(), "{bad}");
        }
    }
}
