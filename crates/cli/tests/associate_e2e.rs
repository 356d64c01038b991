//! `mvassoc associate` end to end (issue 12) on a small synthetic dataset with
//! the geometric method (no matcher needed): every output file, the
//! identities schema round trip (every input box present exactly once, with
//! the coordinates it was read with), cycle consistency, the MOT files read
//! back as `--boxes`, and one-line errors for bad arguments. `fused` needs
//! XFeat's weights and is `#[ignore]`d (CI runs it).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::process::Command;

fn mvassoc(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mvassoc")).args(args).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A 4-frame, 14-person dataset at 640x360.
fn dataset(tmp: &Path) -> PathBuf {
    let ds = tmp.join("ds");
    let (ok, _, err) = mvassoc(&["synth", "--bodies", "mannequin", "--out", s(&ds), "--frames", "4", "--people", "14", "--size", "640x360", "--quiet"]);
    assert!(ok, "synth: {err}");
    ds
}

/// Every annotated box: (frame, 1-based camera) → boxes `[xmin, ymin, xmax, ymax]`.
fn input_boxes(ds: &Path) -> BTreeMap<(u64, u64), Vec<[f64; 4]>> {
    let mut out: BTreeMap<(u64, u64), Vec<[f64; 4]>> = BTreeMap::new();
    for e in std::fs::read_dir(ds.join("annotations_positions")).unwrap() {
        let p = e.unwrap().path();
        let frame: u64 = p.file_stem().unwrap().to_str().unwrap().parse().unwrap();
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        for person in v.as_array().unwrap() {
            for view in person["views"].as_array().unwrap() {
                if view["xmin"].as_i64() == Some(-1) {
                    continue;
                }
                let b = ["xmin", "ymin", "xmax", "ymax"].map(|k| view[k].as_f64().unwrap());
                out.entry((frame, view["viewNum"].as_u64().unwrap() + 1)).or_default().push(b);
            }
        }
    }
    out
}

fn sorted(mut v: Vec<[f64; 4]>) -> Vec<[f64; 4]> {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v
}

#[test]
fn associate_writes_consistent_identities_and_every_output() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let out = tmp.path().join("assoc");
    let (ok, md, err) = mvassoc(&["associate", "--dataset", s(&ds), "--method", "geometric", "--size", "640x360", "--out", s(&out)]);
    assert!(ok, "associate: {err}");
    assert!(err.contains("over 21 overlapping pairs"), "{err}");
    assert!(md.contains("| multi-view |") && md.contains("| pairwise (each pair alone) |") && md.contains("IDF1"), "{md}");
    for f in ["identities.json", "ground.csv", "metrics.json", "metrics.md", "map.png", "mosaic_0.png"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    for c in 1..=7 {
        assert!(out.join(format!("mot/C{c}.txt")).is_file());
    }
    for png in ["map.png", "mosaic_0.png"] {
        let img = image::open(out.join(png)).unwrap().to_rgb8();
        let distinct: std::collections::HashSet<_> = img.pixels().map(|p| p.0).collect();
        assert!(distinct.len() > 20, "{png} looks blank");
    }

    // The schema round trip: every input box is in exactly one person, with
    // the coordinates it was read with; a person has at most one box per
    // camera (a map by camera); ids are unique in a frame.
    let ids: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("identities.json")).unwrap()).unwrap();
    assert_eq!(ids["method"], "geometric");
    assert_eq!(ids["cameras"], serde_json::json!([1, 2, 3, 4, 5, 6, 7]));
    let mut written: BTreeMap<(u64, u64), Vec<[f64; 4]>> = BTreeMap::new();
    let mut track_of_box: HashMap<(u64, u64, [u64; 4]), u64> = HashMap::new();
    for f in ids["frames"].as_array().unwrap() {
        let frame = f["frame"].as_u64().unwrap();
        let mut seen = std::collections::HashSet::new();
        for p in f["people"].as_array().unwrap() {
            let id = p["id"].as_u64().unwrap();
            assert!(seen.insert(id), "id {id} twice in frame {frame}");
            for (cam, b) in p["boxes"].as_object().unwrap() {
                let b: [f64; 4] = serde_json::from_value(b.clone()).unwrap();
                let cam: u64 = cam.parse().unwrap();
                written.entry((frame, cam)).or_default().push(b);
                track_of_box.insert((frame, cam, b.map(|x| x.to_bits())), id);
            }
        }
    }
    let input = input_boxes(&ds);
    assert_eq!(input.keys().collect::<Vec<_>>(), written.keys().collect::<Vec<_>>());
    for (k, v) in &input {
        assert_eq!(sorted(v.clone()), sorted(written[k].clone()), "frame/camera {k:?}");
    }
    // MOT lines: one per box, with the person's global id.
    for c in 1..=7u64 {
        let text = std::fs::read_to_string(out.join(format!("mot/C{c}.txt"))).unwrap();
        let n: usize = input.iter().filter(|((_, cam), _)| *cam == c).map(|(_, v)| v.len()).sum();
        assert_eq!(text.lines().count(), n, "C{c}");
        for line in text.lines() {
            let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            assert_eq!(v.len(), 10);
            let b = [v[2], v[3], v[2] + v[4], v[3] + v[5]];
            assert_eq!(track_of_box.get(&(v[0] as u64, c, b.map(|x| x.to_bits()))), Some(&(v[1] as u64)), "{line}");
        }
    }

    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let mv = &m["multiview"];
    assert_eq!(mv["inconsistent_triplets"], 0, "multi-view answers are cycle-consistent by construction");
    assert_eq!(mv["triplets"], 35 * 4);
    assert!(mv["pooled"]["f1"].as_f64().unwrap() >= 0.97, "{mv}");
    assert!(mv["pooled"]["f1"].as_f64().unwrap() >= m["pairwise"]["pooled"]["f1"].as_f64().unwrap() - 0.01, "{m}");
    assert_eq!(mv["per_pair"].as_array().unwrap().len(), 21);
    assert!(m["idf1"].as_f64().unwrap() >= 0.9, "{m}");
    assert_eq!(m["identity"].as_array().unwrap().len(), 7);
    // The ids no second view ever supported, as identities.json lists them.
    let ids: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("identities.json")).unwrap()).unwrap();
    let mut most: BTreeMap<u64, usize> = BTreeMap::new();
    for f in ids["frames"].as_array().unwrap() {
        for p in f["people"].as_array().unwrap() {
            let n = most.entry(p["id"].as_u64().unwrap()).or_default();
            *n = (*n).max(p["boxes"].as_object().unwrap().len());
        }
    }
    let single: Vec<u64> = most.iter().filter(|(_, &n)| n == 1).map(|(&id, _)| id).collect();
    assert_eq!(ids["single_view_ids"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect::<Vec<_>>(), single);
    assert_eq!(m["single_view_ids"].as_u64().unwrap() as usize, single.len());
    let frag = m["ids_per_person"].as_f64().unwrap();
    assert!((1.0..1.5).contains(&frag), "annotation boxes: about one id per person, {frag}");
    // Annotation boxes and the exact calibration: the fused positions are
    // within a few centimetres of the annotated ones (positionID cells are 2.5 cm).
    let g = &m["ground_error"];
    assert!(g["groups"].as_u64().unwrap() > 40 && g["median_cm"].as_f64().unwrap() < 3.0 && g["p90_cm"].as_f64().unwrap() < 6.0, "{g}");
    let csv = std::fs::read_to_string(out.join("ground.csv")).unwrap();
    assert!(csv.starts_with("frame,id,X,Y\n") && csv.lines().count() > 4 * 10);

    // The MOT files are valid --boxes: associating them again (detections
    // equal to the annotations, IoU 1) gives the same association.
    let again = tmp.path().join("again");
    let (ok, _, err) = mvassoc(&[
        "associate", "--dataset", s(&ds), "--method", "geometric", "--size", "640x360", "--boxes", s(&out.join("mot")), "--mosaic", "none",
        "--out", s(&again),
    ]);
    assert!(ok, "associate --boxes: {err}");
    let m2: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(again.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m2["multiview"]["pooled"]["f1"], mv["pooled"]["f1"]);
    assert!(m2["multiview"]["pooled_end_to_end"]["f1"].is_number());
    // Detections equal to the annotations: a perfect detector in every camera,
    // and the same positions; a run on annotations reports no detector.
    assert_eq!(m2["detector_pooled"]["f1"], 1.0, "{m2}");
    assert_eq!(m2["end_to_end_bound"], 1.0, "{m2}");
    assert_eq!(m2["detector"].as_array().unwrap().len(), 7);
    assert_eq!(m2["ground_error"], m["ground_error"]);
    assert!(m.get("detector").is_none() && m.get("detector_pooled").is_none());
    assert!(std::fs::read_to_string(again.join("metrics.md")).unwrap().contains("The detector against the annotations"));
    assert!(!again.join("mosaic_0.png").exists());

    // A subset of cameras and explicit pairs.
    let sub = tmp.path().join("sub");
    let (ok, _, err) = mvassoc(&[
        "associate", "--dataset", s(&ds), "--method", "geometric", "--size", "640x360", "--cameras", "1,4,7", "--mosaic", "none", "--out",
        s(&sub),
    ]);
    assert!(ok, "{err}");
    let m3: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(sub.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m3["pairs"], serde_json::json!([[1, 4], [1, 7], [4, 7]]));
    assert!(sub.join("mot/C4.txt").is_file() && !sub.join("mot/C2.txt").exists());

    // Each pair's exclusivity is on by default and recorded; off on request.
    assert_eq!(m["pair_exclusivity"], true);
    let plain = tmp.path().join("plain");
    let (ok, md, err) = mvassoc(&[
        "associate", "--dataset", s(&ds), "--method", "geometric", "--size", "640x360", "--no-pair-exclusivity", "--mosaic", "none", "--out",
        s(&plain),
    ]);
    assert!(ok, "{err}");
    assert!(md.contains("camera pairs, without pair exclusivity)"), "{md}");
    let m4: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(plain.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m4["pair_exclusivity"], false);
    assert_eq!(m4["multiview"]["inconsistent_triplets"], 0);
    // The same pairwise baseline either way: only the clustering's scores change.
    assert_eq!(m4["pairwise"], m["pairwise"]);
}

#[test]
fn associate_refuses_bad_arguments_in_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let out = tmp.path().join("o");
    let cases: [(&[&str], &str); 5] = [
        (&["--cameras", "1"], "at least two cameras"),
        (&["--cameras", "1,9"], "camera 9 does not exist"),
        (&["--cameras", "1,x"], "'x' is not a camera number"),
        (&["--cameras", "2,3", "--pairs", "1-4"], "pair 1,4 is not a pair of the cameras associated"),
        (&["--track-gate-cm", "-5"], "--track-gate-cm -5 must be a positive number"),
    ];
    for (extra, want) in cases {
        let mut args = vec!["associate", "--dataset", s(&ds), "--method", "geometric", "--size", "640x360", "--out", s(&out)];
        args.extend_from_slice(extra);
        let (ok, _, err) = mvassoc(&args);
        assert!(!ok, "{extra:?} succeeded");
        assert!(err.contains(want) && err.trim().lines().count() == 1, "{extra:?}: {err}");
    }
    assert!(!out.join("identities.json").exists(), "nothing written on error");
}

/// With XFeat's weights (CI fetches them): the recommended method.
#[test]
#[ignore = "needs XFeat's weights (mvassoc models fetch xfeat); .ci/run runs it"]
fn associate_fused_with_xfeat() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let out = tmp.path().join("fused");
    let cache = tmp.path().join("cache");
    let (ok, _, err) = mvassoc(&[
        "associate", "--dataset", s(&ds), "--method", "fused", "--size", "640x360", "--frames", "first:3", "--cache-dir", s(&cache), "--out",
        s(&out),
    ]);
    assert!(ok, "{err}");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["method"], "fused");
    assert_eq!(m["multiview"]["inconsistent_triplets"], 0);
    assert!(m["multiview"]["pooled"]["f1"].as_f64().unwrap() >= 0.95, "{m}");
}
