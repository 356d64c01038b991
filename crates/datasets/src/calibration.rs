//! Calibration files of the WILDTRACK family (OpenCV FileStorage XML).
//!
//! Intrinsics: an opencv-matrix node `camera_matrix` (3x3) and
//! `distortion_coefficients` (must be zero: the method assumes undistorted
//! images, as in WILDTRACK's `intrinsic_zero`). Extrinsics: `rvec` and `tvec`,
//! either as plain text (WILDTRACK) or as opencv-matrix nodes (MultiviewX).

use crate::io::{read_text, write_atomic};
use crate::DatasetError;
use nalgebra::{Matrix3, Vector3};
use std::path::Path;

fn parse_numbers(path: &Path, node: &str, text: &str) -> Result<Vec<f64>, DatasetError> {
    text.split_whitespace()
        .map(|tok| {
            let v: f64 = tok
                .parse()
                .map_err(|_| DatasetError::new(path, format!("<{node}>: '{tok}' is not a number")))?;
            if !v.is_finite() {
                return Err(DatasetError::new(path, format!("<{node}>: value '{tok}' is not finite")));
            }
            Ok(v)
        })
        .collect()
}

/// The numbers of a node, whether plain text or an opencv-matrix (`<data>`).
fn node_numbers(path: &Path, doc: &roxmltree::Document, name: &str, expected: usize) -> Result<Vec<f64>, DatasetError> {
    let node = doc
        .descendants()
        .find(|n| n.has_tag_name(name))
        .ok_or_else(|| DatasetError::new(path, format!("no <{name}> node")))?;
    let text: String = match node.children().find(|n| n.has_tag_name("data")) {
        Some(data) => data.text().unwrap_or("").to_string(),
        None => node.text().unwrap_or("").to_string(),
    };
    let values = parse_numbers(path, name, &text)?;
    if values.len() != expected {
        return Err(DatasetError::new(
            path,
            format!("<{name}> has {} numbers, expected {expected}", values.len()),
        ));
    }
    Ok(values)
}

fn parse_xml<'a>(path: &Path, text: &'a str) -> Result<roxmltree::Document<'a>, DatasetError> {
    roxmltree::Document::parse(text).map_err(|e| DatasetError::new(path, format!("malformed XML: {e}")))
}

/// Reads the camera matrix K of an intrinsic calibration file.
pub fn parse_intrinsics(path: &Path) -> Result<Matrix3<f64>, DatasetError> {
    let text = read_text(path)?;
    let doc = parse_xml(path, &text)?;
    let k = node_numbers(path, &doc, "camera_matrix", 9)?;
    if doc.descendants().any(|n| n.has_tag_name("distortion_coefficients")) {
        let dist = doc.descendants().find(|n| n.has_tag_name("distortion_coefficients")).unwrap();
        let text = dist.children().find(|n| n.has_tag_name("data")).and_then(|d| d.text()).unwrap_or("");
        let d = parse_numbers(path, "distortion_coefficients", text)?;
        if d.iter().any(|&v| v != 0.0) {
            return Err(DatasetError::new(
                path,
                "distortion coefficients are not zero; use undistorted images and calibrations/intrinsic_zero",
            ));
        }
    }
    let m = Matrix3::from_row_slice(&k);
    if m.determinant().abs() < 1e-9 || m[(2, 2)] == 0.0 {
        return Err(DatasetError::new(path, "camera_matrix is singular"));
    }
    Ok(m)
}

/// Reads `(rvec, tvec)` of an extrinsic calibration file.
pub fn parse_extrinsics(path: &Path) -> Result<(Vector3<f64>, Vector3<f64>), DatasetError> {
    let text = read_text(path)?;
    let doc = parse_xml(path, &text)?;
    let r = node_numbers(path, &doc, "rvec", 3)?;
    let t = node_numbers(path, &doc, "tvec", 3)?;
    Ok((Vector3::from_row_slice(&r), Vector3::from_row_slice(&t)))
}

/// Writes an intrinsic file in WILDTRACK's style (zero distortion).
pub fn write_intrinsics(path: &Path, k: &Matrix3<f64>) -> Result<(), DatasetError> {
    let data: Vec<String> = (0..3).flat_map(|r| (0..3).map(move |c| (r, c))).map(|(r, c)| format!("{:?}", k[(r, c)])).collect();
    let xml = format!(
        "<?xml version=\"1.0\"?>\n<opencv_storage>\n<camera_matrix type_id=\"opencv-matrix\">\n  <rows>3</rows>\n  <cols>3</cols>\n  <dt>d</dt>\n  <data>\n    {}</data></camera_matrix>\n<distortion_coefficients type_id=\"opencv-matrix\">\n  <rows>1</rows>\n  <cols>5</cols>\n  <dt>d</dt>\n  <data>\n    0. 0. 0. 0. 0.</data></distortion_coefficients>\n</opencv_storage>\n",
        data.join(" ")
    );
    write_atomic(path, xml.as_bytes())
}

/// Writes an extrinsic file in WILDTRACK's plain-text style.
pub fn write_extrinsics(path: &Path, rvec: &Vector3<f64>, tvec: &Vector3<f64>) -> Result<(), DatasetError> {
    let j = |v: &Vector3<f64>| format!("{:?} {:?} {:?}", v.x, v.y, v.z);
    let xml = format!(
        "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<opencv_storage>\n  <rvec>{}</rvec>\n  <tvec>{}</tvec>\n</opencv_storage>\n",
        j(rvec),
        j(tvec)
    );
    write_atomic(path, xml.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_both_extrinsic_styles() {
        let dir = tempfile::tempdir().unwrap();
        let plain = dir.path().join("plain.xml");
        std::fs::write(&plain, "<?xml version=\"1.0\"?><opencv_storage><rvec>1 2 3</rvec><tvec>4 5 6</tvec></opencv_storage>").unwrap();
        let matrix = dir.path().join("matrix.xml");
        std::fs::write(
            &matrix,
            "<?xml version=\"1.0\"?><opencv_storage><rvec type_id=\"opencv-matrix\"><rows>3</rows><cols>1</cols><dt>d</dt><data>1. 2. 3.</data></rvec><tvec type_id=\"opencv-matrix\"><rows>3</rows><cols>1</cols><dt>d</dt><data>4. 5. 6.</data></tvec></opencv_storage>",
        )
        .unwrap();
        let a = parse_extrinsics(&plain).unwrap();
        let b = parse_extrinsics(&matrix).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.0, Vector3::new(1.0, 2.0, 3.0));
    }

    #[test]
    fn round_trips_written_files() {
        let dir = tempfile::tempdir().unwrap();
        let k = Matrix3::new(1743.4478759765625, 0.0, 934.5202026367188, 0.0, 1735.1566162109375, 444.3987731933594, 0.0, 0.0, 1.0);
        let p = dir.path().join("intr.xml");
        write_intrinsics(&p, &k).unwrap();
        assert_eq!(parse_intrinsics(&p).unwrap(), k);
        let e = dir.path().join("extr.xml");
        let (r, t) = (Vector3::new(1.759099006652832, 0.467, -0.3316), Vector3::new(-525.89, 45.4, 986.7));
        write_extrinsics(&e, &r, &t).unwrap();
        assert_eq!(parse_extrinsics(&e).unwrap(), (r, t));
    }

    #[test]
    fn bad_files_name_the_file_and_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.xml");
        let missing = parse_extrinsics(&p).unwrap_err().to_string();
        assert!(missing.contains("x.xml") && missing.contains("not found"), "{missing}");
        std::fs::write(&p, "<opencv_storage><rvec>1 2 3</rvec>").unwrap();
        let e = parse_extrinsics(&p).unwrap_err().to_string();
        assert!(e.contains("malformed XML"), "{e}");
        std::fs::write(&p, "<opencv_storage><rvec>1 nan 3</rvec><tvec>1 2 3</tvec></opencv_storage>").unwrap();
        let e = parse_extrinsics(&p).unwrap_err().to_string();
        assert!(e.contains("not finite") || e.contains("not a number"), "{e}");
        std::fs::write(&p, "<opencv_storage><rvec>1 inf 3</rvec><tvec>1 2 3</tvec></opencv_storage>").unwrap();
        assert!(parse_extrinsics(&p).unwrap_err().to_string().contains("not finite"));
        std::fs::write(&p, "<opencv_storage><rvec>1 2</rvec><tvec>1 2 3</tvec></opencv_storage>").unwrap();
        assert!(parse_extrinsics(&p).unwrap_err().to_string().contains("expected 3"));
        std::fs::write(&p, "").unwrap();
        assert!(parse_extrinsics(&p).unwrap_err().to_string().contains("empty"));
    }
}
