//! Detector boxes as input (docs/METHOD.md §5.2): one MOTChallenge text file
//! per camera, `C1.txt … C7.txt`, lines `frame,id,x,y,w,h,conf[,...]` — x, y
//! the top-left corner and w, h the size in pixels at the dataset's native
//! resolution, `frame` the annotation frame number, `id` -1 for plain
//! detector output; further columns are ignored. A box reads as the
//! continuous rectangle `[x, x + w] x [y, y + h]` (TrackEval's convention).
//! Or, for detectors that write it, the `annotations_positions` JSON layout
//! (one `<frame>.json` per frame, `personID` -1 allowed).

use crate::annotations::parse_annotations;
use crate::ids::{CameraIndex, FrameId};
use crate::io::read_text;
use crate::DatasetError;
use mvassoc_geometry::PixelBox;
use std::collections::BTreeMap;
use std::path::Path;

/// One detector box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// The box at native resolution, exactly as read.
    pub bbox: PixelBox,
    /// The detector's confidence.
    pub confidence: f64,
    /// The track id the file gives (-1 for plain detector output).
    pub track_id: i64,
}

/// Every camera's detections, by annotation frame number.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Detections {
    /// `per_camera[c][frame]`: the detections of camera `c` (0-based) in that frame.
    pub per_camera: Vec<BTreeMap<u32, Vec<Detection>>>,
}

impl Detections {
    /// Reads `dir`: `C1.txt … C{n}.txt` (MOTChallenge) when `C1.txt` exists,
    /// else `*.json` files in the annotation layout. Detections with a
    /// confidence below `min_conf` are dropped (the JSON layout has no
    /// confidence: every box counts as 1).
    pub fn read_dir(dir: &Path, num_cameras: usize, min_conf: f64) -> Result<Self, DatasetError> {
        if !dir.is_dir() {
            return Err(DatasetError::new(dir, "--boxes folder not found"));
        }
        if dir.join("C1.txt").is_file() {
            Self::read_mot_dir(dir, num_cameras, min_conf)
        } else {
            Self::read_json_dir(dir, num_cameras)
        }
    }

    fn read_mot_dir(dir: &Path, num_cameras: usize, min_conf: f64) -> Result<Self, DatasetError> {
        let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::new(dir, format!("cannot list the folder: {e}")))?;
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if let Some(n) = name.strip_prefix('C').and_then(|r| r.strip_suffix(".txt")).and_then(|n| n.parse::<usize>().ok()) {
                if n == 0 || n > num_cameras {
                    return Err(DatasetError::new(
                        e.path(),
                        format!("camera {n} does not exist: this dataset has cameras 1..{num_cameras}"),
                    ));
                }
            }
        }
        let mut per_camera = Vec::with_capacity(num_cameras);
        for c in 1..=num_cameras {
            let path = dir.join(format!("C{c}.txt"));
            if !path.is_file() {
                return Err(DatasetError::new(&path, "missing: --boxes needs one MOTChallenge file per camera (C1.txt ...)"));
            }
            per_camera.push(parse_mot(&path, min_conf)?);
        }
        Ok(Self { per_camera })
    }

    fn read_json_dir(dir: &Path, num_cameras: usize) -> Result<Self, DatasetError> {
        let mut per_camera = vec![BTreeMap::new(); num_cameras];
        let mut any = false;
        let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::new(dir, format!("cannot list the folder: {e}")))?;
        let mut files: Vec<_> = entries.flatten().map(|e| e.path()).collect();
        files.sort();
        for path in files {
            let Some(frame) = path
                .extension()
                .filter(|e| *e == "json")
                .and_then(|_| path.file_stem())
                .and_then(|s| s.to_str())
                .and_then(|s| s.parse::<u32>().ok())
            else {
                continue;
            };
            any = true;
            let ann = parse_annotations(&path, FrameId(frame), num_cameras)?;
            for (c, frames) in per_camera.iter_mut().enumerate() {
                let dets: Vec<Detection> = ann
                    .boxes_in(CameraIndex(c))
                    .into_iter()
                    .map(|(k, b)| Detection { bbox: b, confidence: 1.0, track_id: ann.persons[k].person_id })
                    .collect();
                frames.insert(frame, dets);
            }
        }
        if !any {
            return Err(DatasetError::new(dir, "no C1.txt ... (MOTChallenge) and no <frame>.json files: not a --boxes folder"));
        }
        Ok(Self { per_camera })
    }

    /// The detections of camera `c` in `frame` (empty when it has none).
    pub fn in_frame(&self, c: CameraIndex, frame: FrameId) -> &[Detection] {
        self.per_camera.get(c.0).and_then(|m| m.get(&frame.0)).map_or(&[], Vec::as_slice)
    }

    /// Frame numbers that have detections in some camera but are not in
    /// `known` (a run ignores them; the CLI says how many).
    pub fn frames_not_in(&self, known: &[FrameId]) -> usize {
        let mut frames: Vec<u32> = self.per_camera.iter().flat_map(|m| m.keys().copied()).collect();
        frames.sort_unstable();
        frames.dedup();
        frames.iter().filter(|f| !known.iter().any(|k| k.0 == **f)).count()
    }
}

/// The folder inside a detections folder, written by `mvassoc synth`, whose
/// `C1.txt …` repeat the detections line for line with the id column set to
/// the personID of the simulated person each box was drawn round (-1 for a
/// false alarm): the answer a correct association pairs, which §5.2's
/// scoring may count differently (a visible-part box that misses its
/// person's annotated box by IoU is background there).
pub const SIMULATED_SOURCES_DIR: &str = "sources";

impl Detections {
    /// `dir/sources` when it exists ([`SIMULATED_SOURCES_DIR`]), read with the
    /// same `min_conf` and checked to hold exactly these detections' boxes,
    /// frame by frame and in order.
    pub fn read_simulated_sources(&self, dir: &Path, min_conf: f64) -> Result<Option<Detections>, DatasetError> {
        let sdir = dir.join(SIMULATED_SOURCES_DIR);
        if !sdir.is_dir() {
            return Ok(None);
        }
        let sources = Self::read_mot_dir(&sdir, self.per_camera.len(), min_conf)?;
        for (c, (dets, srcs)) in self.per_camera.iter().zip(&sources.per_camera).enumerate() {
            let file = sdir.join(format!("C{}.txt", c + 1));
            let frames = dets.keys().chain(srcs.keys()).copied().collect::<std::collections::BTreeSet<u32>>();
            for f in frames {
                let (d, s) = (dets.get(&f).map_or(&[][..], Vec::as_slice), srcs.get(&f).map_or(&[][..], Vec::as_slice));
                if d.len() != s.len() {
                    return Err(DatasetError::new(&file, format!("frame {f}: {} boxes where {} has {}", s.len(), dir.join(format!("C{}.txt", c + 1)).display(), d.len())));
                }
                if let Some(k) = d.iter().zip(s).position(|(d, s)| d.bbox != s.bbox) {
                    return Err(DatasetError::new(&file, format!("frame {f}: box {} is not the detection's box of the same line", k + 1)));
                }
            }
        }
        Ok(Some(sources))
    }
}

/// Largest coordinate or size a box may have, pixels.
pub const MAX_PIXEL: f64 = 1e7;

/// Parses one MOTChallenge file: frame number -> detections.
pub fn parse_mot(path: &Path, min_conf: f64) -> Result<BTreeMap<u32, Vec<Detection>>, DatasetError> {
    // An empty file is a camera whose detector found nobody (unlike an
    // annotation file, where 0 bytes means a broken write).
    if std::fs::metadata(path).is_ok_and(|m| m.len() == 0) {
        return Ok(BTreeMap::new());
    }
    let text = read_text(path)?;
    let mut out: BTreeMap<u32, Vec<Detection>> = BTreeMap::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let at = |msg: String| DatasetError::new(path, format!("line {}: {msg}", k + 1));
        let cols: Vec<&str> = line.split(',').map(str::trim).collect();
        if cols.len() < 7 {
            return Err(at(format!("{} columns; MOTChallenge lines are frame,id,x,y,w,h,conf[,...]", cols.len())));
        }
        let num = |i: usize, name: &str| -> Result<f64, DatasetError> {
            // Escaped: a stray control character in the file must not break the one-line error.
            let v: f64 = cols[i].parse().map_err(|_| at(format!("{name} '{}' is not a number", cols[i].escape_debug())))?;
            if !v.is_finite() {
                return Err(at(format!("{name} is {v}")));
            }
            Ok(v)
        };
        let frame = num(0, "frame")?;
        if frame < 0.0 || frame.fract() != 0.0 || frame > u32::MAX as f64 {
            return Err(at(format!("frame {frame} is not a frame number")));
        }
        let id = num(1, "id")?;
        if id.fract() != 0.0 {
            return Err(at(format!("id {id} is not an integer")));
        }
        let (x, y, w, h) = (num(2, "x")?, num(3, "y")?, num(4, "width")?, num(5, "height")?);
        if w <= 0.0 || h <= 0.0 {
            return Err(at(format!("box size {w}x{h} is not positive")));
        }
        // Far enough out, x + w rounds back to x in f64; no camera has such pixels.
        if [x, y, w, h].iter().any(|v| v.abs() > MAX_PIXEL) {
            return Err(at(format!("box {x},{y},{w},{h} lies beyond ±{MAX_PIXEL} px")));
        }
        if x + w <= x || y + h <= y {
            return Err(at(format!("box size {w}x{h} is below the precision of its corner {x},{y}")));
        }
        let confidence = num(6, "confidence")?;
        if confidence < min_conf {
            continue;
        }
        out.entry(frame as u32).or_default().push(Detection {
            bbox: PixelBox { xmin: x, ymin: y, xmax: x + w, ymax: y + h },
            confidence,
            track_id: id as i64,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn reads_mot_lines_with_extra_columns_and_filters_by_confidence() {
        let t = tempfile::tempdir().unwrap();
        let p = write(t.path(), "C1.txt", "0,-1,10,20,30,60,0.9,-1,-1,-1\n\n0,-1,100,20,30,60,0.2\n5,3,1.5,2.5,10,20,0.7\n");
        let m = parse_mot(&p, 0.5).unwrap();
        assert_eq!(m[&0].len(), 1);
        assert_eq!(m[&0][0].bbox, PixelBox { xmin: 10.0, ymin: 20.0, xmax: 40.0, ymax: 80.0 });
        assert_eq!(m[&5][0].track_id, 3);
        assert_eq!(parse_mot(&p, 0.0).unwrap()[&0].len(), 2);
    }

    #[test]
    fn bad_lines_name_the_file_and_line() {
        let t = tempfile::tempdir().unwrap();
        for (text, want) in [
            ("0,-1,10,20,30\n", "line 1: 5 columns"),
            ("0,-1,10,20,30,60,0.9\n0,-1,10,20,0,60,0.9\n", "line 2: box size 0x60 is not positive"),
            ("0,-1,10,20,-3,60,0.9\n", "not positive"),
            ("0,-1,-9e18,20,10,60,0.9\n", "beyond"),
            ("0,-1,NaN,20,3,60,0.9\n", "x is NaN"),
            ("0,-1,10,20,3,60,inf\n", "confidence is inf"),
            ("x,-1,10,20,3,60,1\n", "frame 'x' is not a number"),
            ("0,-1,1,2,3,4,1\r{\n", "confidence '1\\r{' is not a number"),
            ("-5,-1,10,20,3,60,1\n", "frame -5 is not a frame number"),
            ("2.5,-1,10,20,3,60,1\n", "not a frame number"),
        ] {
            let p = write(t.path(), "C1.txt", text);
            let e = parse_mot(&p, 0.0).unwrap_err().to_string();
            assert!(e.contains("C1.txt") && e.contains(want), "{text:?}: {e}");
            assert_eq!(e.lines().count(), 1);
        }
    }

    #[test]
    fn folders_need_every_camera_and_no_unknown_one() {
        let t = tempfile::tempdir().unwrap();
        write(t.path(), "C1.txt", "0,-1,10,20,30,60,0.9\n");
        let e = Detections::read_dir(t.path(), 2, 0.0).unwrap_err().to_string();
        assert!(e.contains("C2.txt") && e.contains("missing"), "{e}");
        write(t.path(), "C2.txt", "");
        let d = Detections::read_dir(t.path(), 2, 0.0).unwrap();
        assert_eq!(d.in_frame(CameraIndex(0), FrameId(0)).len(), 1);
        assert!(d.in_frame(CameraIndex(1), FrameId(0)).is_empty());
        assert_eq!(d.frames_not_in(&[FrameId(5)]), 1);
        write(t.path(), "C3.txt", "");
        let e = Detections::read_dir(t.path(), 2, 0.0).unwrap_err().to_string();
        assert!(e.contains("C3.txt") && e.contains("camera 3 does not exist"), "{e}");
        let e = Detections::read_dir(&t.path().join("nope"), 2, 0.0).unwrap_err().to_string();
        assert!(e.contains("not found"));
    }

    #[test]
    fn reads_the_annotation_json_layout() {
        let t = tempfile::tempdir().unwrap();
        let views = |x: i32| format!(r#"[{{"viewNum":0,"xmin":{x},"ymin":0,"xmax":{},"ymax":50}},{{"viewNum":1,"xmin":-1,"ymin":-1,"xmax":-1,"ymax":-1}}]"#, x + 20);
        write(t.path(), "00000005.json", &format!(r#"[{{"personID":-1,"positionID":-1,"views":{}}}]"#, views(3)));
        let d = Detections::read_dir(t.path(), 2, 0.0).unwrap();
        assert_eq!(d.in_frame(CameraIndex(0), FrameId(5))[0].bbox.xmin, 3.0);
        assert!(d.in_frame(CameraIndex(1), FrameId(5)).is_empty());
        let empty = tempfile::tempdir().unwrap();
        assert!(Detections::read_dir(empty.path(), 2, 0.0).unwrap_err().to_string().contains("not a --boxes folder"));
    }

    #[test]
    fn simulated_sources_must_repeat_the_detections_line_for_line() {
        let t = tempfile::tempdir().unwrap();
        write(t.path(), "C1.txt", "0,-1,10,20,30,60,0.9\n0,-1,50,20,30,60,0.3\n1,-1,10,20,30,60,0.9\n");
        write(t.path(), "C2.txt", "");
        let d = Detections::read_dir(t.path(), 2, 0.5).unwrap();
        assert_eq!(d.read_simulated_sources(t.path(), 0.5).unwrap(), None, "no sources/ folder");
        let src = t.path().join(SIMULATED_SOURCES_DIR);
        std::fs::create_dir(&src).unwrap();
        write(&src, "C1.txt", "0,7,10,20,30,60,0.9\n0,-1,50,20,30,60,0.3\n1,4,10,20,30,60,0.9\n");
        write(&src, "C2.txt", "");
        let s = d.read_simulated_sources(t.path(), 0.5).unwrap().unwrap();
        let ids = |f| s.in_frame(CameraIndex(0), FrameId(f)).iter().map(|d| d.track_id).collect::<Vec<_>>();
        assert_eq!((ids(0), ids(1)), (vec![7], vec![4]), "filtered by the same confidence");
        write(&src, "C1.txt", "0,7,10,20,30,60,0.9\n1,4,11,20,30,60,0.9\n");
        let e = d.read_simulated_sources(t.path(), 0.5).unwrap_err().to_string();
        assert!(e.contains("sources") && e.contains("C1.txt") && e.contains("frame 1: box 1 is not"), "{e}");
        write(&src, "C1.txt", "0,7,10,20,30,60,0.9\n");
        let e = d.read_simulated_sources(t.path(), 0.5).unwrap_err().to_string();
        assert!(e.contains("frame 1: 0 boxes where") && e.contains("has 1"), "{e}");
        assert_eq!(e.lines().count(), 1);
    }
}
