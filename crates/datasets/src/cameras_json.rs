//! `cameras.json`: one documented file with a whole rig's calibration, for
//! rigs that are not in WILDTRACK's layout (docs/METHOD.md §7.2.1; selected
//! with `--calibration FILE`).
//!
//! ```json
//! {
//!   "unit": "cm",
//!   "cameras": [
//!     {"name": "C1", "image_size": [1920, 1080],
//!      "K": [[1743.4, 0, 934.5], [0, 1735.2, 444.4], [0, 0, 1]],
//!      "distortion": [-0.26, 0.08, 0.0012, -0.0007, -0.01],
//!      "rvec": [1.759, 0.467, -0.332],
//!      "t": [-525.9, 45.4, 986.7]}
//!   ],
//!   "ground_grid": {"origin": [-300, -900], "cell": 2.5, "cols": 480, "rows": 1440}
//! }
//! ```
//!
//! Camera order is C1, C2, ... The model is `x ~ K D(R X + t)` with `D`
//! OpenCV's distortion (docs/METHOD.md §0.1) and `R` given either as `R` (3x3,
//! world to camera) or as a Rodrigues vector `rvec` (exactly one of the two).
//! Checks: finite numbers, K upper triangular with last row `[0, 0, 1]` and positive
//! focal lengths, R orthonormal within 1e-6 with determinant +1, positive image
//! sizes, distortion as OpenCV's vectors (0, 4, 5, 8, 12 or 14 numbers, only
//! k1, k2, p1, p2, k3 non-zero), unique names, a known unit. Unknown keys are
//! errors (a misspelt "distorsion" must not pass as no distortion). Every error
//! is one line naming the file and the JSON path (`cameras[2].K[1]`).

use crate::calibration::distortion_from_opencv;
use crate::io::{read_text, write_atomic};
use crate::DatasetError;
use mvassoc_geometry::{rodrigues, rotation_to_rvec, Camera, ImageSize};
use nalgebra::{Matrix3, Vector3};
use serde_json::{json, Map, Value};
use std::path::Path;

/// The ground grid of a rig (positionID = row * cols + col; cell (0, 0) at
/// `origin`), in the file's unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundGrid {
    /// World position of cell (0, 0).
    pub origin: (f64, f64),
    /// Cell size.
    pub cell: f64,
    /// Cells along X.
    pub cols: u32,
    /// Cells along Y.
    pub rows: u32,
}

/// The content of a `cameras.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct RigCalibration {
    /// World units per centimetre of the file's `unit`.
    pub units_per_cm: f64,
    /// The cameras' names, in camera order.
    pub names: Vec<String>,
    /// The cameras, in camera order (C1 first), each at its image size.
    pub cameras: Vec<Camera>,
    /// The ground grid, when the file gives one.
    pub grid: Option<GroundGrid>,
}

/// World units per centimetre of a unit name.
pub fn units_per_cm(unit: &str) -> Option<f64> {
    match unit {
        "mm" => Some(10.0),
        "cm" => Some(1.0),
        "m" => Some(0.01),
        _ => None,
    }
}

struct Reader<'a> {
    path: &'a Path,
}

impl Reader<'_> {
    fn err(&self, at: &str, msg: impl std::fmt::Display) -> DatasetError {
        DatasetError::new(self.path, format!("{at}: {msg}"))
    }

    fn object<'v>(&self, v: &'v Value, at: &str, allowed: &[&str]) -> Result<&'v Map<String, Value>, DatasetError> {
        let o = v.as_object().ok_or_else(|| self.err(at, format!("expected an object, found {}", kind(v))))?;
        if let Some(k) = o.keys().find(|k| !allowed.contains(&k.as_str())) {
            return Err(self.err(at, format!("unknown key {k:?} (expected {})", allowed.join(", "))));
        }
        Ok(o)
    }

    fn field<'v>(&self, o: &'v Map<String, Value>, at: &str, key: &str) -> Result<&'v Value, DatasetError> {
        o.get(key).ok_or_else(|| self.err(at, format!("missing \"{key}\"")))
    }

    fn number(&self, v: &Value, at: &str) -> Result<f64, DatasetError> {
        match v.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => Err(self.err(at, format!("expected a finite number, found {}", kind(v)))),
        }
    }

    fn numbers(&self, v: &Value, at: &str, len: Option<usize>) -> Result<Vec<f64>, DatasetError> {
        let a = v.as_array().ok_or_else(|| self.err(at, format!("expected a list of numbers, found {}", kind(v))))?;
        if let Some(n) = len {
            if a.len() != n {
                return Err(self.err(at, format!("has {} numbers, expected {n}", a.len())));
            }
        }
        a.iter().enumerate().map(|(i, x)| self.number(x, &format!("{at}[{i}]"))).collect()
    }

    fn matrix3(&self, v: &Value, at: &str) -> Result<Matrix3<f64>, DatasetError> {
        let rows = v.as_array().filter(|a| a.len() == 3).ok_or_else(|| self.err(at, "expected 3 rows of 3 numbers"))?;
        let mut m = Matrix3::zeros();
        for (r, row) in rows.iter().enumerate() {
            let vals = self.numbers(row, &format!("{at}[{r}]"), Some(3))?;
            for (c, x) in vals.into_iter().enumerate() {
                m[(r, c)] = x;
            }
        }
        Ok(m)
    }

    fn count(&self, v: &Value, at: &str) -> Result<u32, DatasetError> {
        v.as_u64()
            .filter(|&n| n > 0 && n <= u32::MAX as u64)
            .map(|n| n as u32)
            .ok_or_else(|| self.err(at, format!("expected a positive integer, found {}", kind(v))))
    }

    fn camera(&self, v: &Value, at: &str) -> Result<(String, Camera), DatasetError> {
        let o = self.object(v, at, &["name", "image_size", "K", "distortion", "rvec", "R", "t"])?;
        let name = self.field(o, at, "name")?;
        let name = name
            .as_str()
            .filter(|s| !s.trim().is_empty())
            .ok_or_else(|| self.err(&format!("{at}.name"), format!("expected a non-empty string, found {}", kind(name))))?
            .to_string();
        let size_at = format!("{at}.image_size");
        let s = self.field(o, at, "image_size")?;
        let sa = s.as_array().filter(|a| a.len() == 2).ok_or_else(|| self.err(&size_at, "expected [width, height]"))?;
        let size = ImageSize::new(self.count(&sa[0], &format!("{size_at}[0]"))?, self.count(&sa[1], &format!("{size_at}[1]"))?);
        let k_at = format!("{at}.K");
        let k = self.matrix3(self.field(o, at, "K")?, &k_at)?;
        if k[(1, 0)] != 0.0 || k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 || k[(2, 2)] != 1.0 {
            return Err(self.err(&k_at, "K must be upper triangular with last row [0, 0, 1]"));
        }
        if k[(0, 0)] <= 0.0 || k[(1, 1)] <= 0.0 {
            return Err(self.err(&k_at, format!("focal lengths must be positive (fx = {}, fy = {})", k[(0, 0)], k[(1, 1)])));
        }
        let distortion = match o.get("distortion") {
            None | Some(Value::Null) => mvassoc_geometry::Distortion::NONE,
            Some(d) => {
                let d_at = format!("{at}.distortion");
                distortion_from_opencv(&self.numbers(d, &d_at, None)?).map_err(|e| self.err(&d_at, e))?
            }
        };
        let r = match (o.get("rvec"), o.get("R")) {
            (Some(rv), None) => rodrigues(&Vector3::from_row_slice(&self.numbers(rv, &format!("{at}.rvec"), Some(3))?)),
            (None, Some(rm)) => {
                let r_at = format!("{at}.R");
                let r = self.matrix3(rm, &r_at)?;
                let ortho = (r.transpose() * r - Matrix3::identity()).abs().max();
                if ortho > 1e-6 {
                    return Err(self.err(&r_at, format!("R is not orthonormal (|R^T R - I| = {ortho:.1e} > 1e-6)")));
                }
                if (r.determinant() - 1.0).abs() > 1e-6 {
                    return Err(self.err(&r_at, format!("det R = {:.6}, expected +1 (a reflection, not a rotation)", r.determinant())));
                }
                r
            }
            (Some(_), Some(_)) => return Err(self.err(at, "give the rotation once: \"rvec\" or \"R\", not both")),
            (None, None) => return Err(self.err(at, "missing the rotation: \"rvec\" (Rodrigues vector) or \"R\" (3x3)")),
        };
        let t = Vector3::from_row_slice(&self.numbers(self.field(o, at, "t")?, &format!("{at}.t"), Some(3))?);
        let cam = Camera::new(k, r, t, size).map_err(|e| self.err(at, e))?;
        let cam = cam.with_distortion(distortion).map_err(|e| self.err(&format!("{at}.distortion"), e))?;
        Ok((name, cam))
    }
}

/// A JSON value's kind, for messages (never its full text: a mutated file may
/// hold a megabyte string, or a newline that would break the line).
fn kind(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => n.to_string(),
        Value::String(s) if s.chars().count() <= 20 => format!("{s:?}"),
        Value::String(_) => "a string".into(),
        Value::Array(a) => format!("a list of {}", a.len()),
        Value::Object(_) => "an object".into(),
    }
}

/// Reads and checks a `cameras.json`.
pub fn read_cameras_json(path: &Path) -> Result<RigCalibration, DatasetError> {
    let text = read_text(path)?;
    let v: Value = serde_json::from_str(&text).map_err(|e| DatasetError::new(path, format!("malformed JSON: {e}")))?;
    let r = Reader { path };
    let o = r.object(&v, "top level", &["unit", "cameras", "ground_grid"])?;
    let unit = r.field(o, "top level", "unit")?;
    let units_per_cm = unit
        .as_str()
        .and_then(units_per_cm)
        .ok_or_else(|| r.err("unit", format!("expected \"mm\", \"cm\" or \"m\", found {}", kind(unit))))?;
    let list = r.field(o, "top level", "cameras")?;
    let list = list.as_array().ok_or_else(|| r.err("cameras", format!("expected a list of cameras, found {}", kind(list))))?;
    if list.is_empty() {
        return Err(r.err("cameras", "the list is empty"));
    }
    let mut names = Vec::new();
    let mut cameras = Vec::new();
    for (i, c) in list.iter().enumerate() {
        let at = format!("cameras[{i}]");
        let (name, cam) = r.camera(c, &at)?;
        if let Some(j) = names.iter().position(|n| *n == name) {
            return Err(r.err(&format!("{at}.name"), format!("{name:?} is also the name of cameras[{j}]")));
        }
        names.push(name);
        cameras.push(cam);
    }
    let grid = match o.get("ground_grid") {
        None | Some(Value::Null) => None,
        Some(g) => {
            let go = r.object(g, "ground_grid", &["origin", "cell", "cols", "rows"])?;
            let origin = r.numbers(r.field(go, "ground_grid", "origin")?, "ground_grid.origin", Some(2))?;
            let cell = r.number(r.field(go, "ground_grid", "cell")?, "ground_grid.cell")?;
            if cell <= 0.0 {
                return Err(r.err("ground_grid.cell", format!("{cell} is not positive")));
            }
            let cols = r.count(r.field(go, "ground_grid", "cols")?, "ground_grid.cols")?;
            let rows = r.count(r.field(go, "ground_grid", "rows")?, "ground_grid.rows")?;
            if cols as u64 * rows as u64 > 1 << 26 {
                return Err(r.err("ground_grid", format!("{cols} x {rows} cells is more than 2^26")));
            }
            Some(GroundGrid { origin: (origin[0], origin[1]), cell, cols, rows })
        }
    };
    Ok(RigCalibration { units_per_cm, names, cameras, grid })
}

/// Writes a `cameras.json` (rotations as `rvec`; the unit given by name).
pub fn write_cameras_json(path: &Path, unit: &str, names: &[String], cameras: &[Camera], grid: Option<GroundGrid>) -> Result<(), DatasetError> {
    if units_per_cm(unit).is_none() {
        return Err(DatasetError::new(path, format!("unit {unit:?} is not mm, cm or m")));
    }
    let cams: Vec<Value> = names
        .iter()
        .zip(cameras)
        .map(|(n, c)| {
            let rows = |m: &Matrix3<f64>| (0..3).map(|r| (0..3).map(|k| m[(r, k)]).collect::<Vec<_>>()).collect::<Vec<_>>();
            json!({
                "name": n,
                "image_size": [c.size.width, c.size.height],
                "K": rows(&c.k),
                "distortion": c.distortion.coefficients(),
                "rvec": rotation_to_rvec(&c.r).as_slice(),
                "t": c.t.as_slice(),
            })
        })
        .collect();
    let mut v = json!({ "unit": unit, "cameras": cams });
    if let Some(g) = grid {
        v["ground_grid"] = json!({"origin": [g.origin.0, g.origin.1], "cell": g.cell, "cols": g.cols, "rows": g.rows});
    }
    let text = serde_json::to_string_pretty(&v).expect("serialisable") + "\n";
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{
  "unit": "cm",
  "cameras": [
    {"name": "C1", "image_size": [1920, 1080],
     "K": [[1743.4, 0, 934.5], [0, 1735.2, 444.4], [0, 0, 1]],
     "distortion": [-0.26, 0.08, 0.0012, -0.0007, -0.01],
     "rvec": [1.759, 0.467, -0.332], "t": [-525.9, 45.4, 986.7]},
    {"name": "C2", "image_size": [1920, 1080],
     "K": [[1700, 0, 960], [0, 1700, 540], [0, 0, 1]],
     "R": [[1, 0, 0], [0, 0, -1], [0, 1, 0]], "t": [0, 300, 1000]}
  ]
}"#;

    fn check(text: &str) -> Result<RigCalibration, String> {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cameras.json");
        std::fs::write(&p, text).unwrap();
        read_cameras_json(&p).map_err(|e| {
            let s = e.to_string();
            assert!(s.contains("cameras.json") && !s.contains('\n'), "{s}");
            s
        })
    }

    #[test]
    fn reads_a_rig_and_writes_it_back() {
        let rig = check(GOOD).unwrap();
        assert_eq!(rig.names, ["C1", "C2"]);
        assert_eq!(rig.cameras[0].distortion.coefficients(), [-0.26, 0.08, 0.0012, -0.0007, -0.01]);
        assert!(rig.cameras[1].distortion.is_zero());
        assert_eq!(rig.units_per_cm, 1.0);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.json");
        write_cameras_json(&p, "cm", &rig.names, &rig.cameras, None).unwrap();
        let back = read_cameras_json(&p).unwrap();
        for (a, b) in back.cameras.iter().zip(&rig.cameras) {
            assert!((a.r - b.r).norm() < 1e-12 && a.k == b.k && a.t == b.t && a.distortion == b.distortion);
        }
    }

    #[test]
    fn each_bad_input_names_the_file_and_the_field() {
        let cases: &[(&str, &str, &str)] = &[
            ("\"unit\": \"cm\"", "\"unit\": \"ft\"", "unit: expected \"mm\", \"cm\" or \"m\""),
            ("[0, 1735.2, 444.4]", "[1, 1735.2, 444.4]", "cameras[0].K: K must be upper triangular"),
            ("[[1743.4, 0", "[[-1743.4, 0", "cameras[0].K: focal lengths must be positive"),
            ("[0, 0, -1], [0, 1, 0]]", "[0, 0, -1], [0, 1, 0.1]]", "cameras[1].R: R is not orthonormal"),
            ("[[1, 0, 0], [0, 0, -1]", "[[-1, 0, 0], [0, 0, -1]", "cameras[1].R: det R"),
            ("\"R\": [[1", "\"rvec\": [0, 0, 0], \"R\": [[1", "cameras[1]: give the rotation once"),
            ("\"rvec\": [1.759, 0.467, -0.332], ", "", "cameras[0]: missing the rotation"),
            ("[1920, 1080],\n     \"K\": [[1700", "[0, 1080],\n     \"K\": [[1700", "cameras[1].image_size[0]: expected a positive integer"),
            ("-0.0007, -0.01]", "-0.0007, -0.01, 0.2, 0, 0]", "cameras[0].distortion: distortion coefficient k4 = 0.2"),
            ("\"distortion\"", "\"distorsion\"", "cameras[0]: unknown key \"distorsion\""),
            ("\"name\": \"C2\"", "\"name\": \"C1\"", "cameras[1].name: \"C1\" is also the name of cameras[0]"),
            ("\"t\": [0, 300, 1000]", "\"t\": [0, 300]", "cameras[1].t: has 2 numbers, expected 3"),
            ("\"t\": [0, 300, 1000]", "\"t\": [0, 300, \"x\"]", "cameras[1].t[2]: expected a finite number, found \"x\""),
            ("\"t\": [0, 300, 1000]", "\"t\": [0, 300, 1e999]", "malformed JSON"),
            ("]\n}", "]\n", "malformed JSON: EOF while parsing an object at line 12"),
            ("-0.26, 0.08", "-3.0, 0.08", "cameras[0].distortion: degenerate geometry: distortion"),
        ];
        for (from, to, want) in cases {
            assert!(GOOD.contains(from), "{from}");
            let e = check(&GOOD.replacen(from, to, 1)).unwrap_err();
            assert!(e.contains(want), "{to}: {e}");
        }
        assert!(check("{\"unit\": \"m\", \"cameras\": []}").unwrap_err().contains("cameras: the list is empty"));
        assert!(check("[1]").unwrap_err().contains("top level: expected an object"));
    }
}
