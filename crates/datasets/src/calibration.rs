//! Calibration files of the WILDTRACK family (OpenCV FileStorage XML or
//! YAML, docs/METHOD.md §7.2).
//!
//! Intrinsics: an opencv-matrix node `camera_matrix` (3x3) and
//! `distortion_coefficients` (OpenCV's 4, 5, 8, 12 or 14 coefficients; only
//! k1, k2, p1, p2, k3 may be non-zero: WILDTRACK's `intrinsic_original`, zero in
//! its `intrinsic_zero`). Extrinsics: `rvec` and `tvec`, either as plain text
//! (WILDTRACK) or as opencv-matrix nodes (MultiviewX, and YAML).

use crate::filestorage::FileStorage;
use crate::io::{read_text, write_atomic};
use crate::DatasetError;
use mvassoc_geometry::Distortion;
use nalgebra::{Matrix3, Vector3};
use std::path::Path;

/// The intrinsics of one camera: K and the lens distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// The camera matrix.
    pub k: Matrix3<f64>,
    /// The lens distortion (none for `intrinsic_zero`).
    pub distortion: Distortion,
}

/// The names of OpenCV's distortion coefficients, in its order.
const COEFFICIENT_NAMES: [&str; 14] = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y"];

/// OpenCV's distortion vector (4, 5, 8, 12 or 14 coefficients; none at all is
/// no distortion) as the 5-coefficient model: the rational (k4..k6),
/// thin-prism (s1..s4) and tilt (tau_x, tau_y) terms must be zero. The error
/// says what is wrong, without the file.
pub fn distortion_from_opencv(values: &[f64]) -> Result<Distortion, String> {
    if !matches!(values.len(), 0 | 4 | 5 | 8 | 12 | 14) {
        return Err(format!("{} distortion coefficients; OpenCV's vectors have 4, 5, 8, 12 or 14", values.len()));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(format!("distortion coefficient {} is not finite", COEFFICIENT_NAMES[i]));
    }
    if let Some(i) = (5..values.len()).find(|&i| values[i] != 0.0) {
        let model = match i {
            5..=7 => "rational",
            8..=11 => "thin-prism",
            _ => "tilted-sensor",
        };
        return Err(format!(
            "distortion coefficient {} = {} ({model} model) is not supported: only k1, k2, p1, p2, k3 (OpenCV's 5-coefficient model)",
            COEFFICIENT_NAMES[i], values[i]
        ));
    }
    let mut c = [0.0; 5];
    for (d, v) in c.iter_mut().zip(values) {
        *d = *v;
    }
    Distortion::new(c).map_err(|e| e.to_string())
}

/// Whether a calibration file is FileStorage YAML (`%YAML` first, or named
/// `.yml` / `.yaml`) rather than XML.
fn is_yaml(path: &Path, text: &str) -> bool {
    let ext = path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
    text.trim_start_matches('\u{feff}').trim_start().starts_with("%YAML") || matches!(ext.as_deref(), Some("yml" | "yaml"))
}

/// A YAML node with exactly `expected` numbers (or any count for `None`).
fn yaml_numbers(path: &Path, fs: &FileStorage, name: &str, expected: Option<usize>) -> Result<Vec<f64>, DatasetError> {
    let node = fs.get(path, name)?;
    if let Some(n) = expected {
        if node.data.len() != n {
            return Err(DatasetError::new(
                path,
                format!("line {}: {name} has {} numbers, expected {n}", node.line, node.data.len()),
            ));
        }
    }
    Ok(node.data.clone())
}

fn checked_k(path: &Path, k: &[f64]) -> Result<Matrix3<f64>, DatasetError> {
    let m = Matrix3::from_row_slice(k);
    if m.determinant().abs() < 1e-9 || m[(2, 2)] == 0.0 {
        return Err(DatasetError::new(path, "camera_matrix is singular"));
    }
    Ok(m)
}

/// Reads K and the distortion of an intrinsic calibration file (FileStorage
/// XML or YAML). A file without `distortion_coefficients` has none.
pub fn read_intrinsics(path: &Path) -> Result<Intrinsics, DatasetError> {
    let text = read_text(path)?;
    let (k, d) = if is_yaml(path, &text) {
        let fs = FileStorage::parse_yaml(path, &text)?;
        let k = yaml_numbers(path, &fs, "camera_matrix", Some(9))?;
        let d = match fs.find("distortion_coefficients") {
            Some(n) => distortion_from_opencv(&n.data)
                .map_err(|e| DatasetError::new(path, format!("line {}: distortion_coefficients: {e}", n.line)))?,
            None => Distortion::NONE,
        };
        (k, d)
    } else {
        let doc = parse_xml(path, &text)?;
        let k = node_numbers(path, &doc, "camera_matrix", 9)?;
        let d = match doc.descendants().find(|n| n.has_tag_name("distortion_coefficients")) {
            Some(node) => {
                let text = match node.children().find(|n| n.has_tag_name("data")) {
                    Some(data) => data.text().unwrap_or(""),
                    None => node.text().unwrap_or(""),
                };
                let values = parse_numbers(path, "distortion_coefficients", text)?;
                distortion_from_opencv(&values).map_err(|e| DatasetError::new(path, format!("<distortion_coefficients>: {e}")))?
            }
            None => Distortion::NONE,
        };
        (k, d)
    };
    Ok(Intrinsics { k: checked_k(path, &k)?, distortion: d })
}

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

/// Reads the camera matrix K of an intrinsic calibration file whose
/// distortion is zero (`intrinsic_zero`); non-zero distortion is an error
/// here, as K alone would silently drop it ([`read_intrinsics`] reads both).
pub fn parse_intrinsics(path: &Path) -> Result<Matrix3<f64>, DatasetError> {
    let i = read_intrinsics(path)?;
    if !i.distortion.is_zero() {
        return Err(DatasetError::new(
            path,
            "distortion coefficients are not zero; use undistorted images and calibrations/intrinsic_zero",
        ));
    }
    Ok(i.k)
}

/// Reads `(rvec, tvec)` of an extrinsic calibration file.
pub fn parse_extrinsics(path: &Path) -> Result<(Vector3<f64>, Vector3<f64>), DatasetError> {
    let text = read_text(path)?;
    if is_yaml(path, &text) {
        let fs = FileStorage::parse_yaml(path, &text)?;
        let r = yaml_numbers(path, &fs, "rvec", Some(3))?;
        let t = yaml_numbers(path, &fs, "tvec", Some(3))?;
        return Ok((Vector3::from_row_slice(&r), Vector3::from_row_slice(&t)));
    }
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

    const ORIGINAL_XML: &str = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<camera_matrix type_id=\"opencv-matrix\">\n  <rows>3</rows>\n  <cols>3</cols>\n  <dt>d</dt>\n  <data>\n    1743.4478759765625 0. 934.5202026367188 0. 1735.1566162109375\n    444.3987731933594 0. 0. 1.</data></camera_matrix>\n<distortion_coefficients type_id=\"opencv-matrix\">\n  <rows>1</rows>\n  <cols>5</cols>\n  <dt>d</dt>\n  <data>\n    -0.26 0.08 0.0012 -0.0007 -0.01</data></distortion_coefficients>\n</opencv_storage>\n";

    #[test]
    fn reads_distortion_from_xml_and_yaml() {
        let dir = tempfile::tempdir().unwrap();
        let x = dir.path().join("intr_CVLab1.xml");
        std::fs::write(&x, ORIGINAL_XML).unwrap();
        let a = read_intrinsics(&x).unwrap();
        assert_eq!(a.distortion.coefficients(), [-0.26, 0.08, 0.0012, -0.0007, -0.01]);
        let e = parse_intrinsics(&x).unwrap_err().to_string();
        assert!(e.contains("intr_CVLab1.xml") && e.contains("intrinsic_zero"), "{e}");
        let y = dir.path().join("intr_CVLab1.yml");
        std::fs::write(
            &y,
            "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1743.4478759765625, 0., 934.5202026367188, 0.,\n       1735.1566162109375, 444.3987731933594, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 8\n   dt: d\n   data: [ -0.26, 0.08, 0.0012, -0.0007, -0.01, 0., 0., 0. ]\n",
        )
        .unwrap();
        assert_eq!(read_intrinsics(&y).unwrap(), a);
        // A non-zero rational term is refused, naming it.
        std::fs::write(&y, std::fs::read_to_string(&y).unwrap().replace("-0.01, 0., 0.", "-0.01, 0.3, 0.")).unwrap();
        let e = read_intrinsics(&y).unwrap_err().to_string();
        assert!(e.contains("intr_CVLab1.yml: line 9: distortion_coefficients: distortion coefficient k4 = 0.3 (rational model)"), "{e}");
        // Four coefficients (k3 = 0) are accepted; six are not an OpenCV vector.
        std::fs::write(&x, ORIGINAL_XML.replace("<cols>5</cols>", "<cols>4</cols>").replace(" -0.01</data>", "</data>")).unwrap();
        assert_eq!(read_intrinsics(&x).unwrap().distortion.coefficients()[4], 0.0);
        std::fs::write(&x, ORIGINAL_XML.replace(" -0.01</data>", " -0.01 0.5</data>")).unwrap();
        let e = read_intrinsics(&x).unwrap_err().to_string();
        assert!(e.contains("6 distortion coefficients"), "{e}");
        // YAML extrinsics.
        let ey = dir.path().join("extr.yml");
        std::fs::write(&ey, "%YAML:1.0\nrvec: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 1.7, 0.4, -0.3 ]\ntvec: [ -525.9, 45.4, 986.7 ]\n").unwrap();
        assert_eq!(parse_extrinsics(&ey).unwrap(), (Vector3::new(1.7, 0.4, -0.3), Vector3::new(-525.9, 45.4, 986.7)));
        std::fs::write(&ey, "%YAML:1.0\nrvec: [ 1.7, 0.4 ]\ntvec: [ -525.9, 45.4, 986.7 ]\n").unwrap();
        let e = parse_extrinsics(&ey).unwrap_err().to_string();
        assert!(e.contains("extr.yml: line 2: rvec has 2 numbers, expected 3"), "{e}");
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
