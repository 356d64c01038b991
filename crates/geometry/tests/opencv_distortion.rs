//! Parity with OpenCV's lens distortion (issue 11, item 4): projections within
//! 0.01 px of `cv2.projectPoints`, undistortions within 0.01 px of
//! `cv2.undistortPoints` iterated to convergence, and the round trip
//! undistort → distort within 1e-3 px, on the fixture
//! `fixtures/opencv-distortion.json` written by `tools/opencv_distortion_fixture.py`
//! (OpenCV 5.1.0; how to run it is in the script's docstring).
//!
//! OpenCV's `undistortPoints` with its default criteria stops after 5
//! fixed-point iterations: on the fixture that is up to 0.13 px off at the
//! corners of the WILDTRACK-like lens and 62.6 px off for the strong barrel
//! lens (the fixture's `default_vs_tight_max_px`); mvassoc iterates to double
//! precision and is compared with the converged result.

use mvassoc_geometry::{Camera, Distortion, ImageSize, Pixel, WorldPoint};
use nalgebra::{Matrix3, Vector3};
use serde_json::Value;

fn fixture() -> Value {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/opencv-distortion.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn points(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(nums).collect()
}

fn camera(c: &Value, size: ImageSize) -> Camera {
    let k: Vec<f64> = points(&c["K"]).concat();
    let d = nums(&c["dist"]);
    let (r, t) = (nums(&c["rvec"]), nums(&c["tvec"]));
    Camera::from_rvec(Matrix3::from_row_slice(&k), Vector3::from_row_slice(&r), Vector3::from_row_slice(&t), size)
        .unwrap()
        .with_distortion(Distortion::new([d[0], d[1], d[2], d[3], d[4]]).unwrap())
        .unwrap()
}

#[test]
fn matches_opencv_on_the_fixture() {
    let f = fixture();
    let s = nums(&f["image_size"]);
    let size = ImageSize::new(s[0] as u32, s[1] as u32);
    let mut report = Vec::new();
    for c in f["cameras"].as_array().unwrap() {
        let name = c["name"].as_str().unwrap();
        let cam = camera(c, size);
        // Projection: cv2.projectPoints.
        let mut worst_project = 0.0f64;
        for (w, p) in points(&c["world"]).iter().zip(points(&c["projected"])) {
            let q = cam.project(&WorldPoint::new(w[0], w[1], w[2])).expect("in front, inside the model");
            worst_project = worst_project.max((q - Pixel::new(p[0], p[1])).norm());
        }
        // Undistortion: the converged cv2.undistortPoints, and the round trip.
        let mut worst_undistort = 0.0f64;
        let mut worst_default = 0.0f64;
        let mut worst_round_trip = 0.0f64;
        let residual = nums(&c["tight_residual_px"]);
        let tight = points(&c["undistorted_tight"]);
        let default = points(&c["undistorted_default"]);
        for (i, d) in points(&c["distorted"]).iter().enumerate() {
            let p = Pixel::new(d[0], d[1]);
            let u = cam.undistort_pixel(&p);
            assert!(residual[i] < 1e-6, "{name}: OpenCV's tight undistortion did not converge at {p}");
            worst_undistort = worst_undistort.max((u - Pixel::new(tight[i][0], tight[i][1])).norm());
            worst_default = worst_default.max((u - Pixel::new(default[i][0], default[i][1])).norm());
            let back = cam.distort_pixel(&u).expect("inside the model");
            worst_round_trip = worst_round_trip.max((back - p).norm());
        }
        report.push(format!(
            "{name}: project {worst_project:.2e} px, undistort {worst_undistort:.2e} px (OpenCV's default 5 iterations: {worst_default:.3} px), round trip {worst_round_trip:.2e} px"
        ));
        assert!(worst_project <= 0.01, "{name}: projection {worst_project} px from OpenCV");
        assert!(worst_undistort <= 0.01, "{name}: undistortion {worst_undistort} px from OpenCV");
        assert!(worst_round_trip <= 1e-3, "{name}: round trip {worst_round_trip} px");
        // Back-projection agrees with the world points (the foot-point path).
        for w in points(&c["world"]) {
            let x = WorldPoint::new(w[0], w[1], w[2]);
            let q = cam.project(&x).unwrap();
            let back = cam.back_project_to_plane(&q, w[2]).unwrap();
            assert!((back - x).norm() < 1e-6 * (1.0 + cam.depth(&x)), "{name}: {back} vs {x}");
        }
    }
    eprintln!("{}", report.join("\n"));
}

#[test]
fn zero_distortion_is_the_pinhole_camera_bit_for_bit() {
    let f = fixture();
    let c = &f["cameras"][0];
    let size = ImageSize::new(1920, 1080);
    let pinhole = camera(c, size).with_distortion(Distortion::NONE).unwrap();
    for w in points(&c["world"]) {
        let x = WorldPoint::new(w[0], w[1], w[2]);
        let p = pinhole.project(&x).unwrap();
        assert_eq!(Some(p), pinhole.project_ideal(&x));
        assert_eq!(pinhole.undistort_pixel(&p), p);
        assert_eq!(pinhole.distort_pixel(&p), Some(p));
        assert_eq!(pinhole.back_project_to_plane(&p, 0.0), pinhole.back_project_ideal_to_plane(&p, 0.0));
    }
}
