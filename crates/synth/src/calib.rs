//! The seven WILDTRACK cameras (the dataset's published `intrinsic_zero`
//! and `extrinsic` calibrations, embedded from `fixtures/`).

use mvassoc_geometry::{Camera, ImageSize};
use nalgebra::{Matrix3, Vector3};

const INTR: [&str; 7] = [
    include_str!("../../../fixtures/wildtrack-calibrations/intrinsic_zero/intr_CVLab1.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/intrinsic_zero/intr_CVLab2.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/intrinsic_zero/intr_CVLab3.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/intrinsic_zero/intr_CVLab4.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/intrinsic_zero/intr_IDIAP1.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/intrinsic_zero/intr_IDIAP2.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/intrinsic_zero/intr_IDIAP3.xml"),
];
const EXTR: [&str; 7] = [
    include_str!("../../../fixtures/wildtrack-calibrations/extrinsic/extr_CVLab1.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/extrinsic/extr_CVLab2.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/extrinsic/extr_CVLab3.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/extrinsic/extr_CVLab4.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/extrinsic/extr_IDIAP1.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/extrinsic/extr_IDIAP2.xml"),
    include_str!("../../../fixtures/wildtrack-calibrations/extrinsic/extr_IDIAP3.xml"),
];

/// Number of WILDTRACK cameras.
pub const NUM_CAMERAS: usize = 7;

/// WILDTRACK's native image size.
pub const NATIVE_SIZE: ImageSize = ImageSize::new(1920, 1080);

fn numbers_between(text: &str, open: &str, close: &str) -> Vec<f64> {
    let start = text.find(open).expect("embedded calibration has the node") + open.len();
    let end = start + text[start..].find(close).expect("node is closed");
    text[start..end].split_whitespace().map(|t| t.parse().expect("embedded calibration is numeric")).collect()
}

/// The calibration of camera `c` (0-based) as `(K, rvec, tvec)`.
pub fn wildtrack_calibration(c: usize) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
    let intr = INTR[c];
    let km = &intr[intr.find("camera_matrix").unwrap()..];
    let k = numbers_between(km, "<data>", "</data>");
    let r = numbers_between(EXTR[c], "<rvec>", "</rvec>");
    let t = numbers_between(EXTR[c], "<tvec>", "</tvec>");
    (Matrix3::from_row_slice(&k), Vector3::new(r[0], r[1], r[2]), Vector3::new(t[0], t[1], t[2]))
}

/// The seven WILDTRACK cameras at native size (1920x1080).
pub fn wildtrack_cameras() -> Vec<Camera> {
    (0..NUM_CAMERAS)
        .map(|c| {
            let (k, r, t) = wildtrack_calibration(c);
            Camera::from_rvec(k, r, t, NATIVE_SIZE).expect("the published calibration is valid")
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_cameras_match_the_readme() {
        let cams = wildtrack_cameras();
        let c1 = cams[0].centre();
        let c4 = cams[3].centre();
        assert!((c1.x - 910.0).abs() < 2.0 && (c1.y + 584.0).abs() < 2.0 && (c1.z - 289.0).abs() < 2.0, "{c1}");
        assert!((c4.x - 900.0).abs() < 2.0 && (c4.y + 585.0).abs() < 2.0 && (c4.z - 277.0).abs() < 2.0, "{c4}");
        for (i, c) in cams.iter().enumerate() {
            let ctr = c.centre();
            let mid = mvassoc_geometry::Pixel::new(960.0, 540.0);
            let g = c.back_project_to_plane(&mid, 0.0);
            let d = c.ray_direction(&mid).normalize();
            eprintln!("C{}: centre {:.0} {:.0} {:.0}  axis {:.2} {:.2} {:.2} ground {:?}", i + 1, ctr.x, ctr.y, ctr.z, d.x, d.y, d.z, g.map(|g| (g.x as i64, g.y as i64)));
        }
    }
}
