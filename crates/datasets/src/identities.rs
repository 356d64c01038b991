//! Global identities across the cameras, as `mvassoc associate` writes them
//! (docs/METHOD.md §9.4): `identities.json` and one MOTChallenge file per
//! camera. Boxes are in native pixels exactly as they were read, so each can
//! be traced to its input; camera keys are the 1-based camera numbers.
//!
//! ```json
//! {"method": "fused", "cameras": [1, 2, 3],
//!  "frames": [{"frame": 0,
//!              "people": [{"id": 3, "ground": [120.5, 410.0],
//!                          "boxes": {"1": [10, 20, 60, 180], "3": [400, 30, 440, 150]}}]}]}
//! ```

use crate::io::{read_text, write_atomic};
use crate::DatasetError;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::fmt::Write as _;
use std::path::Path;

/// The whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Identities {
    /// The association method that produced the identities (e.g. `fused`).
    pub method: String,
    /// The 1-based cameras associated.
    pub cameras: Vec<usize>,
    /// Per frame, in frame order.
    pub frames: Vec<IdentityFrame>,
    /// The ids seen in one view only, in every frame they appear in (a
    /// false alarm, a fragment of a split association or a person only one
    /// camera sees), ascending; [`Identities::new`] fills it. Absent in
    /// files of earlier versions.
    #[serde(default)]
    pub single_view_ids: Vec<u64>,
}

/// One frame's persons.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentityFrame {
    /// The annotation frame number (`5` for `00000005.json`).
    pub frame: u32,
    /// Every person of the frame; every input box is in exactly one.
    pub people: Vec<GlobalPerson>,
}

/// One person of one frame: a global id, the ground position fused from its
/// views, and at most one box per camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GlobalPerson {
    /// The global id, kept by the same person across frames (from 1).
    pub id: u64,
    /// Ground position `[X, Y]` in the dataset's world unit; `null` when no
    /// foot of the person meets the ground in front of its camera.
    pub ground: Option<[f64; 2]>,
    /// Boxes by 1-based camera number (as a string): `[xmin, ymin, xmax, ymax]`,
    /// native pixels, exactly as read.
    pub boxes: BTreeMap<String, [f64; 4]>,
}

impl Identities {
    /// The identities of `frames`, with their [`Self::single_view_ids`].
    pub fn new(method: String, cameras: Vec<usize>, frames: Vec<IdentityFrame>) -> Self {
        let mut views: BTreeMap<u64, usize> = BTreeMap::new();
        for p in frames.iter().flat_map(|f| &f.people) {
            let n = views.entry(p.id).or_default();
            *n = (*n).max(p.boxes.len());
        }
        let single_view_ids = views.into_iter().filter(|&(_, n)| n <= 1).map(|(id, _)| id).collect();
        Self { method, cameras, frames, single_view_ids }
    }

    /// Writes `identities.json` atomically (a reader never sees half a file).
    pub fn write(&self, path: &Path) -> Result<(), DatasetError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| DatasetError::new(path, e.to_string()))?;
        if let Some(d) = path.parent() {
            crate::io::create_dir_all(d)?;
        }
        write_atomic(path, text.as_bytes())
    }

    /// Reads and validates an `identities.json`: the schema (an unknown or
    /// missing field is an error with its line and column), camera keys
    /// that are numbers listed in `cameras`, finite boxes with
    /// `xmin <= xmax` and `ymin <= ymax`, ids unique within a frame, frames in
    /// increasing order.
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        let text = read_text(path)?;
        let v: Identities = serde_json::from_str(&text).map_err(|e| DatasetError::new(path, e.to_string()))?;
        v.validate().map_err(|m| DatasetError::new(path, m))?;
        Ok(v)
    }

    /// The checks of [`Self::read`], as a message without the path.
    pub fn validate(&self) -> Result<(), String> {
        let cams: HashSet<usize> = self.cameras.iter().copied().collect();
        if cams.len() != self.cameras.len() || cams.contains(&0) {
            return Err(format!("\"cameras\" {:?}: camera numbers are 1-based and listed once", self.cameras));
        }
        let mut previous: Option<u32> = None;
        for f in &self.frames {
            if previous.is_some_and(|p| f.frame <= p) {
                return Err(format!("frame {}: frames must be in increasing order", f.frame));
            }
            previous = Some(f.frame);
            let mut ids = HashSet::new();
            for p in &f.people {
                if !ids.insert(p.id) {
                    return Err(format!("frame {}: id {} appears twice", f.frame, p.id));
                }
                if p.ground.is_some_and(|g| !g.iter().all(|x| x.is_finite())) {
                    return Err(format!("frame {}, id {}: ground position is not finite", f.frame, p.id));
                }
                if p.boxes.is_empty() {
                    return Err(format!("frame {}, id {}: a person has at least one box", f.frame, p.id));
                }
                for (k, b) in &p.boxes {
                    let c: usize = k.parse().map_err(|_| format!("frame {}, id {}: camera key \"{k}\" is not a camera number", f.frame, p.id))?;
                    if !cams.contains(&c) {
                        return Err(format!("frame {}, id {}: camera {c} is not in \"cameras\"", f.frame, p.id));
                    }
                    if !b.iter().all(|x| x.is_finite()) || b[0] > b[2] || b[1] > b[3] {
                        return Err(format!("frame {}, id {}, camera {c}: box {b:?} is not [xmin, ymin, xmax, ymax] with finite values", f.frame, p.id));
                    }
                }
            }
        }
        Ok(())
    }

    /// The MOTChallenge text of camera `camera` (1-based):
    /// `frame,id,x,y,w,h,conf,-1,-1,-1` per box, frames in order. `conf`
    /// gives each box's confidence (1 for annotations) by (frame, id).
    pub fn mot_text(&self, camera: usize, conf: impl Fn(u32, u64) -> f64) -> String {
        let key = camera.to_string();
        let mut s = String::new();
        for f in &self.frames {
            let mut rows: Vec<(u64, [f64; 4])> = f.people.iter().filter_map(|p| p.boxes.get(&key).map(|b| (p.id, *b))).collect();
            rows.sort_by_key(|r| r.0);
            for (id, b) in rows {
                let _ = writeln!(s, "{},{},{},{},{},{},{},-1,-1,-1", f.frame, id, b[0], b[1], b[2] - b[0], b[3] - b[1], conf(f.frame, id));
            }
        }
        s
    }

    /// Writes `dir/C{n}.txt` for every camera (atomically each).
    pub fn write_mot(&self, dir: &Path, conf: impl Fn(usize, u32, u64) -> f64) -> Result<(), DatasetError> {
        crate::io::create_dir_all(dir)?;
        for &c in &self.cameras {
            write_atomic(&dir.join(format!("C{c}.txt")), self.mot_text(c, |f, id| conf(c, f, id)).as_bytes())?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Identities {
        let mut boxes = BTreeMap::new();
        boxes.insert("1".to_string(), [10.0, 20.0, 60.5, 180.0]);
        boxes.insert("3".to_string(), [400.0, 30.0, 440.0, 150.25]);
        let mut one = BTreeMap::new();
        one.insert("2".to_string(), [0.0, 0.0, 5.0, 9.0]);
        Identities::new(
            "fused".into(),
            vec![1, 2, 3],
            vec![IdentityFrame { frame: 5, people: vec![GlobalPerson { id: 3, ground: Some([120.5, 410.0]), boxes }, GlobalPerson { id: 7, ground: None, boxes: one }] }],
        )
    }

    #[test]
    fn round_trips_and_writes_mot() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("identities.json");
        let v = sample();
        v.write(&p).unwrap();
        assert_eq!(Identities::read(&p).unwrap(), v);
        assert_eq!(v.single_view_ids, vec![7], "id 7 has one box, id 3 two");
        assert_eq!(v.mot_text(1, |_, _| 1.0), "5,3,10,20,50.5,160,1,-1,-1,-1\n");
        assert_eq!(v.mot_text(2, |_, _| 1.0), "5,7,0,0,5,9,1,-1,-1,-1\n");
        v.write_mot(&dir.path().join("mot"), |_, _, _| 0.5).unwrap();
        assert_eq!(std::fs::read_to_string(dir.path().join("mot/C3.txt")).unwrap(), "5,3,400,30,40,120.25,0.5,-1,-1,-1\n");
    }

    #[test]
    fn bad_files_name_the_file_and_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("identities.json");
        let cases = [
            (r#"{"method":"m","cameras":[1],"frames":[{"frame":0,"people":[{"id":1,"ground":null,"boxes":{"2":[0,0,1,1]}}]}]}"#, "camera 2 is not in"),
            (r#"{"method":"m","cameras":[1],"frames":[{"frame":0,"people":[{"id":1,"ground":null,"boxes":{"x":[0,0,1,1]}}]}]}"#, "is not a camera number"),
            (r#"{"method":"m","cameras":[1],"frames":[{"frame":0,"people":[{"id":1,"ground":null,"boxes":{"1":[5,0,1,1]}}]}]}"#, "is not [xmin"),
            (r#"{"method":"m","cameras":[1],"frames":[{"frame":0,"people":[{"id":1,"ground":null,"boxes":{"1":[0,0,1,1]}},{"id":1,"ground":null,"boxes":{"1":[0,0,1,1]}}]}]}"#, "id 1 appears twice"),
            (r#"{"method":"m","cameras":[1],"frames":[{"frame":3,"people":[]},{"frame":2,"people":[]}]}"#, "increasing order"),
            (r#"{"method":"m","cameras":[0],"frames":[]}"#, "1-based"),
            (r#"{"method":"m","cameras":[1],"frames":[],"extra":1}"#, "unknown field"),
            (r#"{"method":"m","cameras":[1],"frames":[{"frame":0,"people":[{"id":1,"ground":null,"boxes":{}}]}]}"#, "at least one box"),
            ("{", "EOF"),
        ];
        for (text, want) in cases {
            std::fs::write(&p, text).unwrap();
            let e = Identities::read(&p).unwrap_err().to_string();
            assert!(e.starts_with(&p.display().to_string()) && e.contains(want) && !e.contains('\n'), "{text}: {e}");
        }
    }
}
