//! IDF1 and ID switches against py-motmetrics 1.4 (docs/METHOD.md §9.3): the
//! sequences and the reference's numbers are in
//! `fixtures/motmetrics-identity.json`, written by `tools/motmetrics_fixture.py`
//! (people as boxes, a tracker with swaps, fragmentations, misses, jitter below
//! IoU 0.5 and false alarms; IoU distances with max_iou 0.5).

use mvassoc_assoc::global_eval::{identity_scores, TrackFrame};
use mvassoc_geometry::PixelBox;

fn boxes<T: Copy>(v: &serde_json::Value, id: impl Fn(&serde_json::Value) -> T) -> Vec<(T, PixelBox)> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|e| {
            let b: Vec<f64> = e[1].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            (id(&e[0]), PixelBox { xmin: b[0], ymin: b[1], xmax: b[2], ymax: b[3] })
        })
        .collect()
}

#[test]
fn identity_scores_equal_py_motmetrics() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/motmetrics-identity.json");
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let cases = doc["cases"].as_array().unwrap();
    assert!(cases.len() >= 5);
    for c in cases {
        let frames: Vec<TrackFrame> = c["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| TrackFrame {
                truth: boxes(&f["truth"], |v| v.as_i64().unwrap()),
                predicted: boxes(&f["predicted"], |v| v.as_u64().unwrap()),
            })
            .collect();
        let s = identity_scores(1, &frames);
        let e = &c["expected"];
        let seed = &c["seed"];
        assert_eq!(s.idtp as f64, e["idtp"].as_f64().unwrap(), "seed {seed}: idtp");
        assert_eq!(s.idfp as f64, e["idfp"].as_f64().unwrap(), "seed {seed}: idfp");
        assert_eq!(s.idfn as f64, e["idfn"].as_f64().unwrap(), "seed {seed}: idfn");
        assert_eq!(s.id_switches as f64, e["num_switches"].as_f64().unwrap(), "seed {seed}: ID switches");
        for (ours, theirs) in [(s.idf1, "idf1"), (s.idp, "idp"), (s.idr, "idr")] {
            assert!((ours - e[theirs].as_f64().unwrap()).abs() < 1e-12, "seed {seed}: {theirs} {ours} vs {}", e[theirs]);
        }
    }
}
