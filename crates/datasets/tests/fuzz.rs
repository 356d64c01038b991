//! Fuzz suite of the dataset readers (issue 15, item 1): random bytes and
//! structure-aware mutations of the committed fixtures never panic, never
//! hang, and either give a valid value or an error that names the file.
//!
//! Targets: the calibration XML of both styles (`parse_intrinsics`,
//! `parse_extrinsics`), the annotation JSON (`parse_annotations`), the
//! `mvassoc-synth.json` metadata and `Dataset::open` (with every annotation
//! and image read back) on a mutated copy of `fixtures/wildtrack-mini`, and
//! the value parsers the command line hands to the library
//! (`Dataset::select_frames`, `ImageSize`, `CalibrationError`, `DatasetKind`),
//! the MOTChallenge detections, and the calibrations with lens distortion
//! (issue 11.4): `read_intrinsics` on FileStorage XML and YAML, YAML
//! extrinsics, and `cameras.json` (`read_cameras_json`, and `Dataset::open_with`).
//!
//! `cargo test` runs a fixed-seed slice; the long run is
//! `MVASSOC_FUZZ_CASES=10000 cargo test --release -p mvassoc-datasets --test fuzz`
//! (cases per target; see BENCHMARKS.md, "Fuzzing (issue 15)").

#[path = "fuzz_support/mod.rs"]
mod fuzz_support;

use fuzz_support::{fuzz, input, mutation, names_file, value_string, Input, Mutation, Outcome, JSON, XML};
use mvassoc_datasets::{
    parse_annotations, parse_extrinsics, parse_intrinsics, read_cameras_json, read_intrinsics, CameraIndex, Dataset, DatasetKind, FrameId,
};
use mvassoc_geometry::{CalibrationError, ImageSize};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures")
}

fn mini() -> PathBuf {
    fixtures().join("wildtrack-mini")
}

fn read_dir_files(dir: &Path) -> Vec<Vec<u8>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    paths.sort();
    paths.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// MultiviewX's style: every node an opencv-matrix, single precision.
const MULTIVIEWX_INTRINSICS: &str = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<camera_matrix type_id=\"opencv-matrix\">\n  <rows>3</rows>\n  <cols>3</cols>\n  <dt>f</dt>\n  <data>\n    1.07519995e+03 0. 9.60000000e+02 0. 1.07519995e+03 5.40000000e+02 0.\n    0. 1.</data></camera_matrix>\n<distortion_coefficients type_id=\"opencv-matrix\">\n  <rows>1</rows>\n  <cols>5</cols>\n  <dt>f</dt>\n  <data>\n    0. 0. 0. 0. 0.</data></distortion_coefficients>\n</opencv_storage>\n";
const MULTIVIEWX_EXTRINSICS: &str = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<rvec type_id=\"opencv-matrix\">\n  <rows>3</rows>\n  <cols>1</cols>\n  <dt>d</dt>\n  <data>\n    1.9007833097599512e+00 5.1458138208286578e-01 -4.4117431958346547e-01</data></rvec>\n<tvec type_id=\"opencv-matrix\">\n  <rows>3</rows>\n  <cols>1</cols>\n  <dt>d</dt>\n  <data>\n    -3.3813013671497553e+00 1.2934838328598745e+00 1.0458426773656318e+01</data></tvec>\n</opencv_storage>\n";
/// WILDTRACK's `intrinsic_original` style: non-zero distortion (refused).
const DISTORTED_INTRINSICS: &str = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<camera_matrix type_id=\"opencv-matrix\">\n  <rows>3</rows>\n  <cols>3</cols>\n  <dt>d</dt>\n  <data>\n    1743.4478759765625 0. 934.5202026367188 0. 1735.1566162109375\n    444.3987731933594 0. 0. 1.</data></camera_matrix>\n<distortion_coefficients type_id=\"opencv-matrix\">\n  <rows>1</rows>\n  <cols>5</cols>\n  <dt>d</dt>\n  <data>\n    -0.2 0.1 0. 0. 0.</data></distortion_coefficients>\n</opencv_storage>\n";

fn intrinsic_seeds() -> &'static Vec<Vec<u8>> {
    static S: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    S.get_or_init(|| {
        let mut v = read_dir_files(&mini().join("calibrations/intrinsic_zero"));
        v.extend([MULTIVIEWX_INTRINSICS, DISTORTED_INTRINSICS].map(|s| s.as_bytes().to_vec()));
        v
    })
}

fn extrinsic_seeds() -> &'static Vec<Vec<u8>> {
    static S: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    S.get_or_init(|| {
        let mut v = read_dir_files(&mini().join("calibrations/extrinsic"));
        v.push(MULTIVIEWX_EXTRINSICS.as_bytes().to_vec());
        v
    })
}

fn annotation_seeds() -> &'static Vec<Vec<u8>> {
    static S: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    S.get_or_init(|| {
        let mut v = read_dir_files(&mini().join("annotations_positions"));
        v.push(b"[]".to_vec());
        v
    })
}

/// `mvassoc-synth.json` as `mvassoc synth` writes it, and shorter variants.
fn metadata_seeds() -> &'static Vec<Vec<u8>> {
    static S: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    S.get_or_init(|| {
        [
            "{\n  \"calib_error\": {\n    \"centre_cm\": 5.0,\n    \"rotation_deg\": 0.25\n  },\n  \"calib_seed\": 7,\n  \"cameras\": [\n    1,\n    2,\n    3,\n    4,\n    5,\n    6,\n    7\n  ],\n  \"frames\": 10,\n  \"generator\": \"mvassoc synth\",\n  \"image_size\": \"1920x1080\",\n  \"people\": 25,\n  \"seed\": 1\n}\n",
            "{\"image_size\": \"480x270\", \"cameras\": [1, 4]}",
            "{\"image_size\": \"1280x720\"}",
            "{\"cameras\": [7]}",
            "{}",
        ]
        .map(|s| s.as_bytes().to_vec())
        .to_vec()
    })
}

/// A scratch folder per test binary.
fn scratch() -> &'static Path {
    static D: OnceLock<tempfile::TempDir> = OnceLock::new();
    D.get_or_init(|| tempfile::tempdir().unwrap()).path()
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

// ---------------------------------------------------------------------------
// Calibration XML

#[test]
fn fuzz_intrinsics() {
    let path = scratch().join("intrinsic_zero").join("intr_CVLab1.xml");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    fuzz("intrinsics", 500, input(), |inp: &Input| {
        std::fs::write(&path, inp.bytes(&XML, intrinsic_seeds())).unwrap();
        match parse_intrinsics(&path) {
            Ok(k) => {
                if !finite(k.as_slice()) || k.determinant().abs() < 1e-9 || k[(2, 2)] == 0.0 {
                    return Err(format!("accepted an unusable camera matrix {k:?}"));
                }
                Ok(Outcome::Valid)
            }
            Err(e) => names_file(&e.to_string(), &path),
        }
    });
}

#[test]
fn fuzz_extrinsics() {
    let path = scratch().join("extrinsic").join("extr_CVLab1.xml");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    fuzz("extrinsics", 500, input(), |inp: &Input| {
        std::fs::write(&path, inp.bytes(&XML, extrinsic_seeds())).unwrap();
        match parse_extrinsics(&path) {
            Ok((r, t)) => {
                if !finite(r.as_slice()) || !finite(t.as_slice()) {
                    return Err(format!("accepted non-finite rvec/tvec {r:?} {t:?}"));
                }
                Ok(Outcome::Valid)
            }
            Err(e) => names_file(&e.to_string(), &path),
        }
    });
}

// ---------------------------------------------------------------------------
// Annotation JSON

#[test]
fn fuzz_annotations() {
    let path = scratch().join("annotations").join("00000005.json");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let cameras = prop_oneof![8 => Just(7usize), 1 => Just(6usize), 1 => 0..10usize];
    fuzz("annotations", 500, (input(), cameras), |(inp, cams): &(Input, usize)| {
        std::fs::write(&path, inp.bytes(&JSON, annotation_seeds())).unwrap();
        match parse_annotations(&path, FrameId(5), *cams) {
            Ok(f) => {
                if f.frame != FrameId(5) {
                    return Err(format!("wrong frame {}", f.frame));
                }
                for (i, p) in f.persons.iter().enumerate() {
                    if f.persons[..i].iter().any(|q| q.person_id == p.person_id) {
                        return Err(format!("personID {} twice", p.person_id));
                    }
                    if p.boxes.len() != *cams {
                        return Err(format!("{} boxes for {cams} cameras", p.boxes.len()));
                    }
                    for b in p.boxes.iter().flatten() {
                        if !finite(&[b.xmin, b.ymin, b.xmax, b.ymax]) || b.xmax < b.xmin || b.ymax < b.ymin {
                            return Err(format!("accepted a bad box {b:?}"));
                        }
                    }
                }
                for c in 0..*cams {
                    let _ = f.boxes_in(CameraIndex(c));
                }
                Ok(Outcome::Valid)
            }
            Err(e) => names_file(&e.to_string(), &path),
        }
    });
}

// ---------------------------------------------------------------------------
// Datasets on disk

/// The fixture's files, relative to its root.
fn mini_files() -> &'static Vec<(PathBuf, Vec<u8>)> {
    static F: OnceLock<Vec<(PathBuf, Vec<u8>)>> = OnceLock::new();
    F.get_or_init(|| {
        let mut out = Vec::new();
        for sub in ["calibrations/intrinsic_zero", "calibrations/extrinsic", "annotations_positions"] {
            let mut names: Vec<_> = std::fs::read_dir(mini().join(sub)).unwrap().map(|e| e.unwrap().file_name()).collect();
            names.sort();
            for n in names {
                let rel = Path::new(sub).join(n);
                out.push((rel.clone(), std::fs::read(mini().join(rel)).unwrap()));
            }
        }
        out
    })
}

fn write_tree(root: &Path, files: &[(PathBuf, Vec<u8>)]) {
    for (rel, bytes) in files {
        let p = root.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, bytes).unwrap();
    }
}

/// A 1920x1080 PNG (the fixture's native size) and a 1x1 one, encoded once.
fn pngs() -> &'static (Vec<u8>, Vec<u8>) {
    static P: OnceLock<(Vec<u8>, Vec<u8>)> = OnceLock::new();
    P.get_or_init(|| {
        let enc = |w, h| {
            let mut out = std::io::Cursor::new(Vec::new());
            image::RgbImage::new(w, h).write_to(&mut out, image::ImageFormat::Png).unwrap();
            out.into_inner()
        };
        (enc(1920, 1080), enc(1, 1))
    })
}

/// Names of files a mutation adds to a dataset.
const STRAY_FILES: &[&str] = &[
    "annotations_positions/abc.json",
    "annotations_positions/4294967296.json",
    "annotations_positions/00000001.JSON",
    "annotations_positions/-1.json",
    "annotations_positions/+7.json",
    "annotations_positions/00000000.json.tmp",
    "annotations_positions/.tmp-x.json",
    "annotations_positions/00000003.json",
    "calibrations/intrinsic_zero/intr_Camera1.xml",
    "calibrations/extrinsic/extr_Camera1.xml",
    "calibrations/intrinsic_zero/intr_CVLab8.xml",
    "mvassoc-synth.json",
    "Image_subsets/C1/00000000.png",
    "Image_subsets/C8/00000000.png",
    "Image_subsets/C1/00000000.jpg",
];

/// The folders a mutation may remove or replace.
const FOLDERS: &[&str] = &["calibrations", "calibrations/intrinsic_zero", "calibrations/extrinsic", "annotations_positions", ""];

/// One change to a copy of the mini dataset.
#[derive(Clone, Debug)]
enum DatasetOp {
    /// Mutate one file's bytes (calibration or annotation).
    Mutate(u8, Vec<Mutation>),
    /// Remove one file.
    Remove(u8),
    /// Empty one file.
    Empty(u8),
    /// Replace one file with a folder.
    FileToDir(u8),
    /// Remove a folder (the root itself for "").
    RemoveDir(u8),
    /// Replace a folder with a file.
    DirToFile(u8),
    /// Add a stray file with the given content.
    AddFile(u8, Input),
    /// Add `mvassoc-synth.json`.
    AddMetadata(Input),
    /// Add `Image_subsets/C*` for the cameras in the mask, for the first
    /// `frames` annotated frames: 0 empty files, 1 junk, 2 a 1x1 PNG, 3 a native PNG.
    AddImages(u8, u8, u8),
}

fn dataset_op() -> impl Strategy<Value = DatasetOp> {
    prop_oneof![
        6 => (any::<u8>(), proptest::collection::vec(mutation(), 1..4)).prop_map(|(f, m)| DatasetOp::Mutate(f, m)),
        2 => any::<u8>().prop_map(DatasetOp::Remove),
        1 => any::<u8>().prop_map(DatasetOp::Empty),
        1 => any::<u8>().prop_map(DatasetOp::FileToDir),
        1 => any::<u8>().prop_map(DatasetOp::RemoveDir),
        1 => any::<u8>().prop_map(DatasetOp::DirToFile),
        2 => (any::<u8>(), input()).prop_map(|(n, i)| DatasetOp::AddFile(n, i)),
        2 => input().prop_map(DatasetOp::AddMetadata),
        2 => (any::<u8>(), 0..4u8, 0..4u8).prop_map(|(m, f, k)| DatasetOp::AddImages(m, f, k)),
    ]
}

fn grammar_of(p: &Path) -> &'static fuzz_support::Grammar {
    if p.extension().is_some_and(|e| e == "xml") {
        &XML
    } else {
        &JSON
    }
}

fn apply_op(root: &Path, op: &DatasetOp) {
    let files = mini_files();
    let file = |i: &u8| root.join(&files[*i as usize % files.len()].0);
    let _ = match op {
        DatasetOp::Mutate(i, muts) => {
            let (rel, bytes) = &files[*i as usize % files.len()];
            let seeds: Vec<Vec<u8>> = files.iter().filter(|(r, _)| r.extension() == rel.extension()).map(|(_, b)| b.clone()).collect();
            let mut b = std::fs::read(root.join(rel)).unwrap_or_else(|_| bytes.clone());
            for m in muts {
                m.apply(&mut b, grammar_of(rel), &seeds);
            }
            std::fs::write(root.join(rel), b)
        }
        DatasetOp::Remove(i) => std::fs::remove_file(file(i)),
        DatasetOp::Empty(i) => std::fs::write(file(i), b""),
        DatasetOp::FileToDir(i) => std::fs::remove_file(file(i)).and_then(|_| std::fs::create_dir(file(i))),
        DatasetOp::RemoveDir(i) => std::fs::remove_dir_all(root.join(FOLDERS[*i as usize % FOLDERS.len()])),
        DatasetOp::DirToFile(i) => {
            let d = root.join(FOLDERS[*i as usize % (FOLDERS.len() - 1)]);
            std::fs::remove_dir_all(&d).and_then(|_| std::fs::write(&d, b"not a folder"))
        }
        DatasetOp::AddFile(n, inp) => {
            let p = root.join(STRAY_FILES[*n as usize % STRAY_FILES.len()]);
            let seeds = if p.extension().is_some_and(|e| e == "xml") { intrinsic_seeds() } else { annotation_seeds() };
            std::fs::create_dir_all(p.parent().unwrap()).and_then(|_| std::fs::write(&p, inp.bytes(grammar_of(&p), seeds)))
        }
        DatasetOp::AddMetadata(inp) => std::fs::write(root.join("mvassoc-synth.json"), inp.bytes(&JSON, metadata_seeds())),
        DatasetOp::AddImages(mask, frames, kind) => {
            let (big, small) = pngs();
            let content: &[u8] = match kind {
                0 => b"",
                1 => b"\x89PNG\r\n\x1a\njunk",
                2 => small,
                _ => big,
            };
            let annotated: Vec<&PathBuf> = files.iter().map(|(r, _)| r).filter(|r| r.starts_with("annotations_positions")).collect();
            let mut r = Ok(());
            for c in 1..=8u8 {
                if mask & (1 << (c - 1)) == 0 {
                    continue;
                }
                let dir = root.join(format!("Image_subsets/C{c}"));
                r = r.and(std::fs::create_dir_all(&dir));
                for a in annotated.iter().take(*frames as usize * 13 + 1) {
                    let stem = a.file_stem().unwrap().to_str().unwrap();
                    r = r.and(std::fs::write(dir.join(format!("{stem}.png")), content));
                }
            }
            r
        }
    };
}

/// Checks a `DatasetError` display: one line, naming a path inside the dataset.
fn names_dataset_file(e: &mvassoc_datasets::DatasetError, root: &Path) -> Result<Outcome, String> {
    if !e.path.starts_with(root) {
        return Err(format!("the error names {}, outside the dataset {}: {e}", e.path.display(), root.display()));
    }
    names_file(&e.to_string(), &e.path)
}

/// Reads everything an evaluation reads: every frame's annotations and, with
/// images, the first frame of every camera.
fn read_everything(ds: &Dataset) -> Result<(), String> {
    for &f in &ds.frames {
        match ds.annotations(f) {
            Ok(a) => {
                if a.persons.iter().any(|p| p.boxes.len() != ds.num_cameras()) {
                    return Err(format!("frame {f}: boxes do not match the cameras"));
                }
            }
            Err(e) => {
                if e.path != ds.annotation_path(f) {
                    return Err(format!("frame {f}: the error names {} instead of the annotation file", e.path.display()));
                }
                names_file(&e.to_string(), &e.path)?;
            }
        }
    }
    if ds.has_images {
        for c in 0..ds.num_cameras() {
            match ds.load_image(CameraIndex(c), ds.frames[0]) {
                Ok(img) => {
                    if ImageSize::new(img.width(), img.height()) != ds.description.native_size {
                        return Err("load_image returned an image of the wrong size".into());
                    }
                }
                Err(e) => {
                    names_dataset_file(&e, &ds.root)?;
                }
            }
        }
    }
    Ok(())
}

#[test]
fn fuzz_dataset_open() {
    let base = scratch().join("datasets");
    std::fs::create_dir_all(&base).unwrap();
    let kind = prop_oneof![8 => Just(None), 1 => Just(Some(DatasetKind::Wildtrack)), 1 => Just(Some(DatasetKind::MultiviewX))];
    fuzz("dataset_open", 200, (proptest::collection::vec(dataset_op(), 1..4), kind), |(ops, kind)| {
        let case = tempfile::tempdir_in(&base).unwrap();
        let root = case.path().join("ds");
        write_tree(&root, mini_files());
        for op in ops {
            apply_op(&root, op);
        }
        match Dataset::open(&root, *kind) {
            Ok(ds) => {
                if ds.frames.is_empty() || ds.cameras.len() != ds.description.num_cameras() {
                    return Err(format!("opened an unusable dataset: {} frames, {} cameras", ds.frames.len(), ds.cameras.len()));
                }
                read_everything(&ds)?;
                Ok(Outcome::Valid)
            }
            Err(e) => names_dataset_file(&e, &root),
        }
    });
}

#[test]
fn fuzz_synth_metadata() {
    // A minimal dataset (the fixture's calibrations, one frame) whose only
    // changing file is mvassoc-synth.json.
    let root = scratch().join("metadata-ds");
    let files: Vec<_> = mini_files().iter().filter(|(r, _)| !r.starts_with("annotations_positions")).cloned().collect();
    write_tree(&root, &files);
    std::fs::create_dir_all(root.join("annotations_positions")).unwrap();
    std::fs::write(root.join("annotations_positions/00000000.json"), b"[]").unwrap();
    let meta = root.join("mvassoc-synth.json");
    fuzz("synth_metadata", 300, input(), |inp: &Input| {
        std::fs::write(&meta, inp.bytes(&JSON, metadata_seeds())).unwrap();
        match Dataset::open(&root, None) {
            Ok(ds) => {
                let size = ds.description.native_size;
                if size.width == 0 || size.height == 0 || ds.cameras.iter().any(|c| c.size != size) {
                    return Err(format!("accepted image size {size}"));
                }
                Ok(Outcome::Valid)
            }
            Err(e) => {
                if e.path != meta {
                    return Err(format!("the error names {} instead of the metadata file: {e}", e.path.display()));
                }
                names_file(&e.to_string(), &meta)
            }
        }
    });
}

// ---------------------------------------------------------------------------
// Value parsers (the command line's --frames, --size, --calib-error / --levels, --dataset-kind)

const FRAME_TOKENS: &[&str] = &[
    "0", "1", "5", "9", "10", "45", "195", "200", "-", ",", "first:", ":", " ", "\t", "\n", "4294967295", "4294967296",
    "99999999999999999999", "18446744073709551616", "+", "-1", "x", "é", "first", "last:", "..", "00000005", "0x5",
];

#[test]
fn fuzz_select_frames() {
    let ds = Dataset::open(&mini(), None).unwrap();
    fuzz("select_frames", 400, value_string(FRAME_TOKENS), |spec: &String| match ds.select_frames(spec) {
        Ok(frames) => {
            if frames.is_empty() || frames.iter().any(|f| !ds.frames.contains(f)) {
                return Err(format!("'{spec}' selected {frames:?}"));
            }
            Ok(Outcome::Valid)
        }
        Err(msg) => {
            if !msg.contains("--frames") {
                return Err(format!("the error does not name --frames: {msg:?}"));
            }
            Ok(Outcome::Refused(msg))
        }
    });
}

const SIZE_TOKENS: &[&str] = &[
    "1280", "720", "x", "X", "1", "0", "-1", " ", "4294967295", "4294967296", "1e3", "+5", "×", "ｘ", "1920x1080", "xx",
    "\u{0}", "٣",
];

#[test]
fn fuzz_image_size() {
    fuzz("image_size", 300, value_string(SIZE_TOKENS), |s: &String| match s.parse::<ImageSize>() {
        Ok(size) => {
            if size.width == 0 || size.height == 0 || size.to_string().parse::<ImageSize>() != Ok(size) {
                return Err(format!("'{s}' gave {size}"));
            }
            Ok(Outcome::Valid)
        }
        Err(msg) => {
            if !msg.contains(s.as_str()) {
                return Err(format!("the error does not quote the value: {msg:?}"));
            }
            Ok(Outcome::Refused(msg))
        }
    });
}

const CALIB_TOKENS: &[&str] = &[
    "0", "0.25", "5", "90", "90.0000001", "1e999", "NaN", "inf", "-0", "-1", ",", ":", " ", "1e-300", "1e308", ".", "e",
    "+", "1_0", "١",
];

#[test]
fn fuzz_calibration_error() {
    fuzz("calibration_error", 300, value_string(CALIB_TOKENS), |s: &String| match s.parse::<CalibrationError>() {
        Ok(e) => {
            let ok = e.rotation_deg.is_finite()
                && e.centre_cm.is_finite()
                && e.rotation_deg >= 0.0
                && e.centre_cm >= 0.0
                && e.rotation_deg <= 90.0;
            if !ok {
                return Err(format!("'{s}' gave {e:?}"));
            }
            Ok(Outcome::Valid)
        }
        Err(msg) => {
            if !msg.contains(s.as_str()) {
                return Err(format!("the error does not quote the value: {msg:?}"));
            }
            Ok(Outcome::Refused(msg))
        }
    });
}

#[test]
fn fuzz_dataset_kind() {
    let tokens: &'static [&'static str] = &["wildtrack", "WILDTRACK", "multiviewx", "MultiviewX", "x", " ", "İ", "ß", "K"];
    fuzz("dataset_kind", 200, value_string(tokens), |s: &String| match s.parse::<DatasetKind>() {
        Ok(k) => {
            if !k.to_string().eq_ignore_ascii_case(s) {
                return Err(format!("'{s}' gave {k}"));
            }
            Ok(Outcome::Valid)
        }
        Err(msg) => {
            if !msg.contains(s.as_str()) {
                return Err(format!("the error does not quote the value: {msg:?}"));
            }
            Ok(Outcome::Refused(msg))
        }
    });
}

// ---------------------------------------------------------------------------
// MOTChallenge detections (`--boxes`)

fn mot_seeds() -> &'static Vec<Vec<u8>> {
    static S: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    S.get_or_init(|| {
        vec![
            b"0,-1,10.5,20,30,60,0.9,-1,-1,-1\n0,-1,100,20,30,60,0.2\n5,3,1.5,2.5,10,20,0.7\n".to_vec(),
            b"10,-1,1,2,3,4,1\r\n\r\n15,7,0,0,1919,1079,0.01,1,2,3,4\n".to_vec(),
        ]
    })
}

#[test]
fn fuzz_mot() {
    let path = scratch().join("boxes").join("C1.txt");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    fuzz("mot", 400, input(), |inp: &Input| {
        std::fs::write(&path, inp.bytes(&JSON, mot_seeds())).unwrap();
        match mvassoc_datasets::parse_mot(&path, 0.5) {
            Ok(frames) => {
                for d in frames.values().flatten() {
                    let b = d.bbox;
                    if !finite(&[b.xmin, b.ymin, b.xmax, b.ymax, d.confidence]) || b.xmax <= b.xmin || b.ymax <= b.ymin {
                        return Err(format!("accepted a bad detection {d:?}"));
                    }
                    if d.confidence < 0.5 {
                        return Err(format!("kept a detection below --min-conf: {d:?}"));
                    }
                }
                Ok(Outcome::Valid)
            }
            Err(e) => names_file(&e.to_string(), &path),
        }
    });
}

// ---------------------------------------------------------------------------
// Calibrations with lens distortion (issue 11.4): FileStorage XML and YAML, cameras.json

/// FileStorage YAML's structure: what the mutations insert.
const YAML: fuzz_support::Grammar = fuzz_support::Grammar {
    json: true,
    tokens: &[
        "%YAML:1.0", "%YAML 1.0", "---", "...", "!!opencv-matrix", "!<tag:yaml.org,2002:opencv-matrix>", "rows: 3", "cols: 3",
        "dt: d", "data: [", "]", "[", ",", ":", "\n", "\n   ", "   ", "#", "\"", "camera_matrix:", "distortion_coefficients:",
        "rvec:", "tvec:", "data:", "rows: 99999999999999999999", "cols: 0", "{", "}", "\t", "\r\n", "\u{feff}", "\0", "é",
        "- 1", "&a", "*a", "!!binary", "nan", "1e999",
    ],
    nests: &[("[", "]"), ("{a: ", "}"), ("data: [", "]")],
};

const YAML_INTRINSICS: &str = "%YAML:1.0\n---\ncalibration_time: \"Mon Jan  1 10:00:00 2024\"\nimage_width: 1920\nimage_height: 1080\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1.7434478759765625e+03, 0., 9.3452020263671875e+02, 0.,\n       1.7351566162109375e+03, 4.4439877319335938e+02, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ -2.6000000000000001e-01, 8.0000000000000002e-02,\n       1.1999999999999999e-03, -6.9999999999999999e-04, -1.0e-02 ]\n";
const YAML_INTRINSICS_8: &str = "%YAML:1.0\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1000., 0., 960., 0., 1000., 540., 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 8\n   cols: 1\n   dt: d\n   data: [ -0.3, 0.1, 0., 0., 0., 0., 0., 0. ]\n";
const YAML_EXTRINSICS: &str = "%YAML:1.0\n---\nrvec: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 1.7590990066528320e+00, 4.6710100769996643e-01,\n       -3.3169901371002197e-01 ]\ntvec: [ -5.2589416503906250e+02, 4.5407634735107422e+01, 9.8672351074218750e+02 ]\n";

fn yaml_seeds() -> &'static Vec<Vec<u8>> {
    static S: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    S.get_or_init(|| [YAML_INTRINSICS, YAML_INTRINSICS_8, YAML_EXTRINSICS].map(|s| s.as_bytes().to_vec()).to_vec())
}

/// Accepted intrinsics must make a usable camera: finite, non-singular K and
/// finite distortion coefficients.
fn check_intrinsics(i: &mvassoc_datasets::Intrinsics) -> Result<Outcome, String> {
    let k = i.k;
    if !finite(k.as_slice()) || k.determinant().abs() < 1e-9 || k[(2, 2)] == 0.0 || !finite(&i.distortion.coefficients()) {
        return Err(format!("accepted unusable intrinsics {i:?}"));
    }
    Ok(Outcome::Valid)
}

#[test]
fn fuzz_intrinsics_with_distortion() {
    let path = scratch().join("intrinsic_original").join("intr_CVLab1.xml");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    fuzz("intrinsics_distortion", 400, input(), |inp: &Input| {
        std::fs::write(&path, inp.bytes(&XML, intrinsic_seeds())).unwrap();
        match read_intrinsics(&path) {
            Ok(i) => check_intrinsics(&i),
            Err(e) => names_file(&e.to_string(), &path),
        }
    });
}

#[test]
fn fuzz_filestorage_yaml() {
    let intr = scratch().join("yaml").join("intr_CVLab1.yml");
    let extr = scratch().join("yaml").join("extr_CVLab1.yml");
    std::fs::create_dir_all(intr.parent().unwrap()).unwrap();
    fuzz("filestorage_yaml", 500, input(), |inp: &Input| {
        let bytes = inp.bytes(&YAML, yaml_seeds());
        std::fs::write(&intr, &bytes).unwrap();
        std::fs::write(&extr, &bytes).unwrap();
        let a = match read_intrinsics(&intr) {
            Ok(i) => check_intrinsics(&i)?,
            Err(e) => names_file(&e.to_string(), &intr)?,
        };
        let b = match parse_extrinsics(&extr) {
            Ok((r, t)) if !finite(r.as_slice()) || !finite(t.as_slice()) => return Err(format!("accepted non-finite rvec/tvec {r:?} {t:?}")),
            Ok(_) => Outcome::Valid,
            Err(e) => names_file(&e.to_string(), &extr)?,
        };
        Ok(if a == Outcome::Valid { b } else { a })
    });
}

fn cameras_json_seeds() -> &'static Vec<Vec<u8>> {
    static S: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    S.get_or_init(|| {
        let ds = Dataset::open(&mini(), None).unwrap();
        let names: Vec<String> = (1..=7).map(|i| format!("C{i}")).collect();
        let d = mvassoc_geometry::Distortion::new([-0.26, 0.08, 0.0012, -0.0007, -0.01]).unwrap();
        let cams: Vec<_> = ds.cameras.iter().map(|c| c.clone().with_distortion(d).unwrap()).collect();
        let p = scratch().join("cameras-seed.json");
        mvassoc_datasets::write_cameras_json(&p, "cm", &names, &cams, None).unwrap();
        let with_grid = scratch().join("cameras-seed-grid.json");
        let grid = mvassoc_datasets::GroundGrid { origin: (-3.0, -9.0), cell: 0.025, cols: 480, rows: 1440 };
        mvassoc_datasets::write_cameras_json(&with_grid, "m", &names[..2], &ds.cameras[..2], Some(grid)).unwrap();
        vec![
            std::fs::read(p).unwrap(),
            std::fs::read(with_grid).unwrap(),
            br#"{"unit": "cm", "cameras": [{"name": "a", "image_size": [640, 360], "K": [[500, 0, 320], [0, 500, 180], [0, 0, 1]], "R": [[1, 0, 0], [0, 0, -1], [0, 1, 0]], "t": [0, 300, 1000], "distortion": [-0.1, 0.01, 0, 0]}]}"#.to_vec(),
        ]
    })
}

#[test]
fn fuzz_cameras_json() {
    let path = scratch().join("rig").join("cameras.json");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    fuzz("cameras_json", 500, input(), |inp: &Input| {
        std::fs::write(&path, inp.bytes(&JSON, cameras_json_seeds())).unwrap();
        match read_cameras_json(&path) {
            Ok(rig) => {
                if rig.cameras.is_empty() || rig.names.len() != rig.cameras.len() {
                    return Err(format!("{} names for {} cameras", rig.names.len(), rig.cameras.len()));
                }
                for c in &rig.cameras {
                    let ok = finite(c.k.as_slice())
                        && finite(c.r.as_slice())
                        && finite(c.t.as_slice())
                        && c.k[(0, 0)] > 0.0
                        && c.k[(1, 1)] > 0.0
                        && (c.r.transpose() * c.r - nalgebra::Matrix3::identity()).norm() < 1e-5
                        && c.size.width > 0
                        && c.size.height > 0;
                    if !ok {
                        return Err(format!("accepted an unusable camera {c:?}"));
                    }
                    // The camera's geometry must not panic either.
                    let p = mvassoc_geometry::Pixel::new(c.size.width as f64 / 2.0, c.size.height as f64);
                    let q = c.undistort_pixel(&p);
                    if !(q.x.is_finite() && q.y.is_finite()) {
                        return Err(format!("undistort_pixel({p}) = {q} for {c:?}"));
                    }
                    let _ = c.back_project_to_plane(&p, 0.0);
                }
                Ok(Outcome::Valid)
            }
            Err(e) => names_file(&e.to_string(), &path),
        }
    });
}

#[test]
fn fuzz_dataset_open_with_cameras_json() {
    // The mini dataset's annotations, no calibrations/: the rig comes from the file.
    let root = scratch().join("json-ds");
    let files: Vec<_> = mini_files().iter().filter(|(r, _)| r.starts_with("annotations_positions")).cloned().collect();
    write_tree(&root, &files);
    let path = scratch().join("json-ds-cameras.json");
    fuzz("dataset_open_cameras_json", 150, input(), |inp: &Input| {
        std::fs::write(&path, inp.bytes(&JSON, cameras_json_seeds())).unwrap();
        match Dataset::open_with(&root, None, Some(&path)) {
            Ok(ds) => {
                if ds.cameras.is_empty() || ds.cameras.iter().any(|c| c.size != ds.description.native_size) {
                    return Err("opened a dataset whose cameras do not have its native size".into());
                }
                read_everything(&ds)?;
                Ok(Outcome::Valid)
            }
            Err(e) => {
                if e.path != path && !e.path.starts_with(&root) {
                    return Err(format!("the error names {}: {e}", e.path.display()));
                }
                names_file(&e.to_string(), &e.path)
            }
        }
    });
}

// ---------------------------------------------------------------------------
// identities.json read-back (issue 12's output, docs/METHOD.md §9.4)

fn identities_seeds() -> &'static Vec<Vec<u8>> {
    static S: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    S.get_or_init(|| {
        vec![
            br#"{"method": "fused", "cameras": [1, 2, 3], "frames": [{"frame": 0, "people": [{"id": 3, "ground": [120.5, 410.0], "boxes": {"1": [10, 20, 60.5, 180], "3": [400, 30, 440, 150.25]}}, {"id": 4, "ground": null, "boxes": {"2": [0, 0, 1, 1]}}]}, {"frame": 5, "people": []}]}"#.to_vec(),
            br#"{"method": "geometric", "cameras": [4, 7], "frames": [{"frame": 10, "people": [{"id": 1, "ground": [-3.5, 1e3], "boxes": {"4": [1.5, 2.5, 3.5, 4.5], "7": [100, 200, 300, 400]}}]}]}"#.to_vec(),
        ]
    })
}

#[test]
fn fuzz_identities() {
    use mvassoc_datasets::identities::Identities;
    let path = scratch().join("assoc").join("identities.json");
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    fuzz("identities", 400, input(), |inp: &Input| {
        std::fs::write(&path, inp.bytes(&JSON, identities_seeds())).unwrap();
        match Identities::read(&path) {
            Ok(v) => {
                // What read-back promises: 1-based cameras listed once, frames
                // increasing, ids unique in a frame, boxes finite and ordered on
                // cameras that are listed; and it writes back to itself.
                v.validate().map_err(|e| format!("read accepted what validate refuses: {e}"))?;
                let again = scratch().join("assoc").join("identities-again.json");
                v.write(&again).map_err(|e| e.to_string())?;
                if Identities::read(&again).map_err(|e| e.to_string())? != v {
                    return Err("write then read changed the identities".into());
                }
                for c in &v.cameras {
                    let _ = v.mot_text(*c, |_, _| 1.0);
                }
                Ok(Outcome::Valid)
            }
            Err(e) => names_file(&e.to_string(), &path),
        }
    });
}
