//! The calibrated geometric affinity G of docs/METHOD.md §4: the bottom-centre of each
//! box (where the feet touch the ground) back-projected onto the ground plane
//! Z = 0 of its camera; `G_ij = exp(-d_ij^2 / (2 s^2))` with `d_ij` the ground
//! distance between the two feet.

use crate::AffinityMatrix;
use mvassoc_geometry::{Camera, PixelBox, WorldPoint};

/// Ground points of the boxes' bottom-centres; `None` where the ray misses
/// the ground (a box whose bottom lies above the horizon).
pub fn foot_points(cam: &Camera, boxes: &[PixelBox]) -> Vec<Option<WorldPoint>> {
    boxes.iter().map(|b| cam.back_project_to_plane(&b.bottom_centre(), 0.0)).collect()
}

/// G between the boxes of two views. Cameras and boxes must be at the same
/// resolution (each camera with its own boxes); `sigma` is in world units.
pub fn geometric_affinity(
    cam_a: &Camera,
    boxes_a: &[PixelBox],
    cam_b: &Camera,
    boxes_b: &[PixelBox],
    sigma: f64,
) -> AffinityMatrix {
    let fa = foot_points(cam_a, boxes_a);
    let fb = foot_points(cam_b, boxes_b);
    let k = 1.0 / (2.0 * sigma * sigma);
    AffinityMatrix::from_fn(fa.len(), fb.len(), |i, j| match (fa[i], fb[j]) {
        (Some(p), Some(q)) => (-((p.x - q.x).powi(2) + (p.y - q.y).powi(2)) * k).exp(),
        _ => 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use mvassoc_geometry::ImageSize;
    use nalgebra::Matrix3;

    #[test]
    fn same_foot_gives_affinity_one_and_falls_off_with_distance() {
        let k = Matrix3::new(1000.0, 0.0, 960.0, 0.0, 1000.0, 540.0, 0.0, 0.0, 1.0);
        let cam = Camera::look_at(k, WorldPoint::new(0.0, -300.0, 300.0), WorldPoint::new(0.0, 200.0, 0.0), ImageSize::new(1920, 1080)).unwrap();
        let foot = WorldPoint::new(20.0, 200.0, 0.0);
        let p = cam.project(&foot).unwrap();
        let b = PixelBox { xmin: p.x - 20.0, xmax: p.x + 20.0, ymin: p.y - 150.0, ymax: p.y };
        let g = geometric_affinity(&cam, &[b], &cam, &[b], 50.0);
        assert!((g.get(0, 0) - 1.0).abs() < 1e-9);
        let other = cam.project(&WorldPoint::new(70.0, 200.0, 0.0)).unwrap();
        let b2 = PixelBox { xmin: other.x - 20.0, xmax: other.x + 20.0, ymin: other.y - 150.0, ymax: other.y };
        let g = geometric_affinity(&cam, &[b], &cam, &[b2], 50.0);
        assert!((g.get(0, 0) - (-0.5f64).exp()).abs() < 1e-6, "{}", g.get(0, 0));
    }
}

/// Parameters of the geometric method.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct GeometricParams {
    /// Ground distance scale s, in centimetres (converted to world units
    /// with the dataset description).
    pub ground_sigma_cm: f64,
    /// Assignment gate tau (docs/METHOD.md §1.8).
    pub tau: f64,
}

impl Default for GeometricParams {
    fn default() -> Self {
        Self { ground_sigma_cm: 50.0, tau: 0.05 }
    }
}

/// Associates the boxes of one frame of a pair with G alone.
pub fn associate_frame(
    cam_a: &Camera,
    cam_b: &Camera,
    frame: &crate::eval::PairFrame,
    sigma_world: f64,
    tau: f64,
) -> Vec<(usize, usize)> {
    let g = geometric_affinity(cam_a, &frame.boxes_a, cam_b, &frame.boxes_b, sigma_world);
    crate::assign(&g, tau, |_, _| true)
        .expect("G is finite by construction")
        .into_iter()
        .map(|a| (a.i, a.j))
        .collect()
}

/// Evaluates the geometric method on one pair over annotated frames
/// (cameras at native resolution, as the annotations).
pub fn evaluate_pair(
    desc: &mvassoc_datasets::DatasetDescription,
    cameras: &[Camera],
    frames: &[mvassoc_datasets::FrameAnnotations],
    pair: (mvassoc_datasets::CameraIndex, mvassoc_datasets::CameraIndex),
    params: GeometricParams,
) -> crate::eval::PairResult {
    use rayon::prelude::*;
    let (ca, cb) = (&cameras[pair.0 .0], &cameras[pair.1 .0]);
    let sigma = desc.cm(params.ground_sigma_cm);
    let per_frame = frames
        .par_iter()
        .map(|ann| {
            let pf = crate::eval::PairFrame::new(ann, pair.0, pair.1);
            let pairs = associate_frame(ca, cb, &pf, sigma, params.tau);
            crate::counts::FrameCounts { frame: ann.frame.0, counts: pf.score(&pairs) }
        })
        .collect();
    crate::eval::PairResult::new(pair, "geometric", serde_json::to_value(params).unwrap(), per_frame)
}
