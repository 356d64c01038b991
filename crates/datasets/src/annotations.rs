//! `annotations_positions/*.json`: one file per frame, a JSON array with one
//! object per person (`personID`, `positionID`, and a box per view, all -1
//! where the person is not visible).

use crate::ids::{CameraIndex, FrameId};
use crate::io::{read_text, write_atomic};
use crate::DatasetError;
use mvassoc_geometry::PixelBox;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One annotated person in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Person {
    /// Track id, consistent over time.
    pub person_id: i64,
    /// Ground grid cell of the feet.
    pub position_id: i64,
    /// Box per camera (0-based index), at native resolution; `None` where the
    /// person is not visible.
    pub boxes: Vec<Option<PixelBox>>,
}

/// The annotations of one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameAnnotations {
    /// The frame these annotations belong to (the file's name).
    pub frame: FrameId,
    /// Every annotated person, in file order; a person may be visible in no view.
    pub persons: Vec<Person>,
}

impl FrameAnnotations {
    /// The persons visible in a view, as `(index into persons, box)`.
    pub fn boxes_in(&self, cam: CameraIndex) -> Vec<(usize, PixelBox)> {
        self.persons
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.boxes.get(cam.0).copied().flatten().map(|b| (i, b)))
            .collect()
    }
}

#[derive(Serialize, Deserialize)]
struct RawPerson {
    #[serde(rename = "personID")]
    person_id: i64,
    #[serde(rename = "positionID")]
    position_id: i64,
    views: Vec<RawView>,
}

#[derive(Serialize, Deserialize)]
struct RawView {
    #[serde(rename = "viewNum")]
    view_num: i64,
    xmin: serde_json::Number,
    ymin: serde_json::Number,
    xmax: serde_json::Number,
    ymax: serde_json::Number,
}

/// Parses one annotation file for a dataset with `num_cameras` views.
pub fn parse_annotations(path: &Path, frame: FrameId, num_cameras: usize) -> Result<FrameAnnotations, DatasetError> {
    let text = read_text(path)?;
    let raw: Vec<RawPerson> = serde_json::from_str(&text)
        .map_err(|e| DatasetError::new(path, format!("malformed annotation JSON: {e}")))?;
    let mut persons = Vec::with_capacity(raw.len());
    // A set, not a scan of `persons`: a file with many persons stays linear.
    let mut seen = std::collections::HashSet::with_capacity(raw.len());
    for (k, p) in raw.into_iter().enumerate() {
        let who = format!("person {} (entry {k})", p.person_id);
        let mut boxes = vec![None; num_cameras];
        for v in p.views {
            if v.view_num < 0 || v.view_num as usize >= num_cameras {
                // (A dataset without cameras has no range to show: `0..{n - 1}` would underflow.)
                let range = match num_cameras {
                    0 => "it has no cameras".to_string(),
                    n => format!("0..{}", n - 1),
                };
                return Err(DatasetError::new(
                    path,
                    format!("{who}: viewNum {} is not a camera of this dataset ({range})", v.view_num),
                ));
            }
            let num = |n: &serde_json::Number, name: &str| -> Result<f64, DatasetError> {
                n.as_f64()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| DatasetError::new(path, format!("{who}, view {}: {name} = {n} is not finite", v.view_num)))
            };
            let b = PixelBox { xmin: num(&v.xmin, "xmin")?, ymin: num(&v.ymin, "ymin")?, xmax: num(&v.xmax, "xmax")?, ymax: num(&v.ymax, "ymax")? };
            let slot = &mut boxes[v.view_num as usize];
            if slot.is_some() {
                return Err(DatasetError::new(path, format!("{who}: view {} appears twice", v.view_num)));
            }
            if [b.xmin, b.ymin, b.xmax, b.ymax] == [-1.0; 4] {
                continue;
            }
            if b.xmax < b.xmin || b.ymax < b.ymin {
                return Err(DatasetError::new(
                    path,
                    format!(
                        "{who}, view {}: box has xmax < xmin or ymax < ymin ({}, {}, {}, {})",
                        v.view_num, b.xmin, b.ymin, b.xmax, b.ymax
                    ),
                ));
            }
            *slot = Some(b);
        }
        if !seen.insert(p.person_id) {
            return Err(DatasetError::new(path, format!("personID {} appears twice", p.person_id)));
        }
        persons.push(Person { person_id: p.person_id, position_id: p.position_id, boxes });
    }
    Ok(FrameAnnotations { frame, persons })
}

/// Writes one annotation file in WILDTRACK's format (integer box corners,
/// -1 for views where the person is not visible), atomically.
pub fn write_annotations(path: &Path, persons: &[Person]) -> Result<(), DatasetError> {
    let raw: Vec<RawPerson> = persons
        .iter()
        .map(|p| RawPerson {
            person_id: p.person_id,
            position_id: p.position_id,
            views: p
                .boxes
                .iter()
                .enumerate()
                .map(|(v, b)| {
                    let c = |x: f64| serde_json::Number::from(x.round() as i64);
                    let (x0, y0, x1, y1) = match b {
                        Some(b) => (c(b.xmin), c(b.ymin), c(b.xmax), c(b.ymax)),
                        None => (c(-1.0), c(-1.0), c(-1.0), c(-1.0)),
                    };
                    RawView { view_num: v as i64, xmin: x0, ymin: y0, xmax: x1, ymax: y1 }
                })
                .collect(),
        })
        .collect();
    let text = serde_json::to_string(&raw).expect("annotations serialise");
    write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = r#"[{"personID": 122, "positionID": 456826,
      "views": [{"viewNum": 0, "xmin": 1510, "ymin": 139, "xmax": 1561, "ymax": 299},
                {"viewNum": 1, "xmin": -1, "ymin": -1, "xmax": -1, "ymax": -1}]}]"#;

    fn write(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("00000000.json");
        std::fs::write(&p, text).unwrap();
        (d, p)
    }

    #[test]
    fn parses_the_readme_sample() {
        let (_d, p) = write(SAMPLE);
        let f = parse_annotations(&p, FrameId(0), 7).unwrap();
        assert_eq!(f.persons.len(), 1);
        let b = f.persons[0].boxes[0].unwrap();
        assert_eq!((b.xmin, b.ymin, b.xmax, b.ymax), (1510.0, 139.0, 1561.0, 299.0));
        assert!(f.persons[0].boxes[1..].iter().all(Option::is_none));
        assert_eq!(f.boxes_in(CameraIndex(0)).len(), 1);
        assert_eq!(f.boxes_in(CameraIndex(1)).len(), 0);
    }

    #[test]
    fn round_trips() {
        let (_d, p) = write(SAMPLE);
        let f = parse_annotations(&p, FrameId(0), 7).unwrap();
        write_annotations(&p, &f.persons).unwrap();
        assert_eq!(parse_annotations(&p, FrameId(0), 7).unwrap(), f);
    }

    #[test]
    fn rejects_bad_annotations() {
        let cases = [
            ("", "empty"),
            ("[{\"personID\": 1", "malformed"),
            (r#"[{"personID":1,"positionID":2,"views":[{"viewNum":0,"xmin":50,"ymin":0,"xmax":10,"ymax":9}]}]"#, "xmax < xmin"),
            (r#"[{"personID":1,"positionID":2,"views":[{"viewNum":9,"xmin":0,"ymin":0,"xmax":10,"ymax":9}]}]"#, "viewNum 9"),
            (r#"[{"personID":1,"positionID":2,"views":[{"viewNum":0,"xmin":NaN,"ymin":0,"xmax":10,"ymax":9}]}]"#, "malformed"),
            (r#"[{"personID":1,"positionID":2,"views":[{"viewNum":0,"xmin":1e999,"ymin":0,"xmax":10,"ymax":9}]}]"#, "malformed"),
            (r#"[{"personID":1,"positionID":2,"views":[]},{"personID":1,"positionID":3,"views":[]}]"#, "appears twice"),
        ];
        for (text, want) in cases {
            let (_d, p) = write(text);
            let e = parse_annotations(&p, FrameId(0), 7).unwrap_err().to_string();
            assert!(e.contains("00000000.json") && e.contains(want), "{text}: {e}");
            assert!(!e.contains('\n'), "one line: {e}");
        }
    }

    #[test]
    fn a_view_of_a_dataset_without_cameras_is_an_error_not_a_panic() {
        // Found by the fuzz suite (tests/fuzz.rs): `num_cameras - 1` underflowed.
        let (_d, p) = write(SAMPLE);
        let e = parse_annotations(&p, FrameId(0), 0).unwrap_err().to_string();
        assert!(e.contains("00000000.json") && e.contains("viewNum 0") && e.contains("no cameras"), "{e}");
        let (_d, p) = write("[]");
        assert!(parse_annotations(&p, FrameId(0), 0).unwrap().persons.is_empty());
    }

    #[test]
    fn an_empty_array_is_a_frame_without_people() {
        let (_d, p) = write("[]");
        assert!(parse_annotations(&p, FrameId(5), 7).unwrap().persons.is_empty());
    }
}
