//! Short clips (issue 29): five frames must not move a pair's geometry
//! further than their evidence. A rendered 5-frame clip whose far pair (5,6)
//! shares few people: before the refinement had to pay for its parameters
//! (`mvassoc_assoc::refine::refinement_penalty`), the search fitted a wrong
//! homography to their feet and association F1 fell to 75.7 %; the
//! calibration alone (0.25° / 5 cm off) gives 100 %.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_mvassoc");

#[test]
fn a_five_frame_clip_keeps_the_calibration_where_its_frames_cannot_pay_for_a_change() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("clip");
    let d = ds.to_str().unwrap();
    let o = Command::new(BIN)
        .args(["synth", "--bodies", "mannequin", "--out", d, "--frames", "5", "--people", "22", "--seed", "32", "--calib-error", "0.25,5", "--calib-seed", "32", "--size", "1280x720", "--quiet"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = tmp.path().join("eval");
    let o = Command::new(BIN).args(["eval", "--dataset", d, "--pairs", "5-6", "--method", "geometric", "--out", out.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let p = &v[0];
    assert_eq!(p["pair"], serde_json::json!([5, 6]));
    let f1 = p["f1"].as_f64().unwrap();
    assert!(f1 >= 0.95, "pair (5,6) of a 5-frame clip: F1 {f1} (refinement {})", p["refinement"]);
}
