//! Self-refinement of a pair's ground homography (docs/METHOD.md, robust
//! geometry) on WILDTRACK's real cameras and scenes of known cylinder people:
//! it recovers the true homography from a calibration 1° / 20 cm off, from
//! feet among which 30 % of the nearest partners are wrong, and barely moves
//! an exact one.

use mvassoc_assoc::ground::{Feet, GroundModel, GroundTransfer};
use mvassoc_assoc::refine::{associate, refine, FrameFeet, RefineOptions, Start};
use mvassoc_datasets::scene::random_cylinders;
use mvassoc_datasets::{load_cameras, DatasetDescription, DatasetKind};
use mvassoc_geometry::{perturb_rig, plane_homography, CalibrationError, Camera, Homography, ImageSize, PixelBox};
use std::path::PathBuf;

const SIZE: ImageSize = ImageSize::new(1280, 720);

fn cameras() -> (DatasetDescription, Vec<Camera>) {
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-calibrations");
    let cams = load_cameras(&dir, &desc).unwrap().into_iter().map(|c| c.scaled_to(SIZE)).collect();
    (desc, cams)
}

/// One frame of a pair: feet of both views and the person behind each box.
struct Frame {
    feet: FrameFeet,
    ids_a: Vec<i64>,
    ids_b: Vec<i64>,
}

fn boxes(desc: &DatasetDescription, cam: &Camera, seed: u64, n: usize) -> (Vec<PixelBox>, Vec<i64>) {
    random_cylinders(desc, n, desc.cm(70.0), seed).iter().filter_map(|c| c.standing_box(cam).map(|b| (b, c.person_id))).unzip()
}

/// `frames` frames of `n` people seen by the exact cameras `a`, `b`.
fn scene(desc: &DatasetDescription, a: &Camera, b: &Camera, frames: u64, n: usize) -> Vec<Frame> {
    let focal = |c: &Camera| 0.5 * (c.k[(0, 0)] + c.k[(1, 1)]);
    (0..frames)
        .map(|t| {
            let (ba, ids_a) = boxes(desc, a, 100 + t, n);
            let (bb, ids_b) = boxes(desc, b, 100 + t, n);
            Frame { feet: FrameFeet { a: Feet::of(&ba, focal(a)), b: Feet::of(&bb, focal(b)) }, ids_a, ids_b }
        })
        .collect()
}

/// The largest transfer difference between two homographies over the feet of
/// view a of the people both views see (where a pair's homography is used).
fn max_difference(h1: &Homography, h2: &Homography, frames: &[Frame]) -> f64 {
    frames
        .iter()
        .flat_map(|f| f.feet.a.points.iter().zip(&f.ids_a).filter(|(_, id)| f.ids_b.contains(id)).map(|(p, _)| p))
        .filter_map(|p| Some((h1.apply(p)? - h2.apply(p)?).norm()))
        .fold(0.0, f64::max)
}

/// (correct, wrong, missed) associations of a transfer over the frames.
fn score(gt: &GroundTransfer, frames: &[Frame], m: &GroundModel) -> (usize, usize, usize) {
    let (mut tp, mut fp, mut positives) = (0, 0, 0);
    for f in frames {
        positives += f.ids_a.iter().filter(|id| f.ids_b.contains(id)).count();
        for (i, j) in associate(gt, &f.feet, m, None) {
            if f.ids_a[i] == f.ids_b[j] {
                tp += 1;
            } else {
                fp += 1;
            }
        }
    }
    (tp, fp, positives - tp)
}

fn truth(a: &Camera, b: &Camera) -> Homography {
    plane_homography(a, b, 0.0).unwrap()
}

#[test]
fn exact_calibration_moves_the_homography_by_less_than_half_a_pixel() {
    let (desc, cams) = cameras();
    for (a, b) in [(0, 3), (0, 5), (4, 6)] {
        let frames = scene(&desc, &cams[a], &cams[b], 20, 25);
        let feet: Vec<FrameFeet> = frames.iter().map(|f| f.feet.clone()).collect();
        let h = truth(&cams[a], &cams[b]);
        let r = refine(&h, &feet, &GroundModel::default(), &RefineOptions::default());
        let moved = max_difference(&r.transfer.h_ab, &h, &frames);
        assert!(moved < 0.5, "pair ({},{}): refinement moved the exact homography by {moved} px", a + 1, b + 1);
        let (tp, fp, fn_) = score(&r.transfer, &frames, &GroundModel::default());
        assert_eq!((fp, fn_), (0, 0), "pair ({},{}): {tp} right", a + 1, b + 1);
        assert!(r.residual_after_px.unwrap() < 1.0);
    }
}

#[test]
fn recovers_from_a_calibration_one_degree_and_twenty_centimetres_off() {
    let (desc, cams) = cameras();
    let err = CalibrationError { rotation_deg: 1.0, centre_cm: 20.0 };
    let m = GroundModel::default();
    for seed in 0..3 {
        let off = perturb_rig(&cams, err, 1.0, seed);
        for (a, b) in [(0, 3), (0, 5), (1, 2), (4, 6)] {
            let frames = scene(&desc, &cams[a], &cams[b], 20, 25);
            let feet: Vec<FrameFeet> = frames.iter().map(|f| f.feet.clone()).collect();
            let h0 = truth(&off[a], &off[b]);
            let exact = truth(&cams[a], &cams[b]);
            let r = refine(&h0, &feet, &m, &RefineOptions::default());
            let before = max_difference(&h0, &exact, &frames);
            let after = max_difference(&r.transfer.h_ab, &exact, &frames);
            let (tp, fp, fn_) = score(&r.transfer, &frames, &m);
            let f1 = 2.0 * tp as f64 / (2 * tp + fp + fn_) as f64;
            assert!(
                after < 3.0 && f1 > 0.98,
                "seed {seed} pair ({},{}): {before:.1} px off before, {after:.2} px after ({:?}); F1 {f1:.3}",
                a + 1,
                b + 1,
                r.start
            );
            assert!(r.residual_after_px.unwrap() <= r.residual_before_px.unwrap());
        }
    }
}

#[test]
fn recovers_when_thirty_percent_of_the_nearest_partners_are_wrong() {
    // In every frame 30 % of the people of view a are missing from view b and
    // replaced there by someone else standing about a metre away: the nearest
    // box under the calibration is then the wrong person for them.
    let (desc, cams) = cameras();
    let (a, b) = (0, 3);
    let off = perturb_rig(&cams, CalibrationError { rotation_deg: 0.5, centre_cm: 10.0 }, 1.0, 7);
    let mut frames = scene(&desc, &cams[a], &cams[b], 40, 25);
    let focal = 0.5 * (cams[b].k[(0, 0)] + cams[b].k[(1, 1)]);
    let mut replaced = 0;
    let mut total = 0;
    for (t, f) in frames.iter_mut().enumerate() {
        let people = random_cylinders(&desc, 25, desc.cm(70.0), 100 + t as u64);
        let mut bb: Vec<PixelBox> = Vec::new();
        let mut ids = Vec::new();
        let mut shared = 0;
        for c in &people {
            let Some(bx) = c.standing_box(&cams[b]) else { continue };
            let is_shared = f.ids_a.contains(&c.person_id);
            shared += is_shared as usize;
            if is_shared && shared % 10 < 3 {
                // About a metre away in a direction of its own (wrong
                // partners agree on no common homography).
                let angle = (shared as f64 * 2.399 + t as f64 * 0.7) % std::f64::consts::TAU;
                let mut other = *c;
                other.x += desc.cm(100.0) * angle.cos();
                other.y += desc.cm(100.0) * angle.sin();
                other.person_id += 1000;
                if let Some(ob) = other.standing_box(&cams[b]) {
                    bb.push(ob);
                    ids.push(other.person_id);
                    replaced += 1;
                    total += 1;
                    continue;
                }
            }
            total += is_shared as usize;
            bb.push(bx);
            ids.push(c.person_id);
        }
        f.feet.b = Feet::of(&bb, focal);
        f.ids_b = ids;
    }
    assert!(replaced * 10 >= total * 3 - 10, "{replaced} of {total} shared people replaced");
    let feet: Vec<FrameFeet> = frames.iter().map(|f| f.feet.clone()).collect();
    let m = GroundModel::default();
    let r = refine(&truth(&off[a], &off[b]), &feet, &m, &RefineOptions::default());
    let after = max_difference(&r.transfer.h_ab, &truth(&cams[a], &cams[b]), &frames);
    assert!(after < 3.0, "{after} px from the truth ({:?})", r.start);
    // (Nearly) every true pair is found; a person seen in a only, with a stranger a
    // metre from where they would stand in b, is genuinely ambiguous to
    // geometry, so those pairs are counted, not forbidden.
    let (tp, fp, fn_) = score(&r.transfer, &frames, &m);
    assert!(fn_ * 50 <= tp + fn_, "{tp} right, {fp} wrong, {fn_} missed");
    assert!(fp * 2 < replaced, "{fp} of {replaced} strangers taken");
    assert_ne!(r.start, Start::Unrefined);
}

#[test]
fn five_frames_without_common_people_do_not_buy_a_searched_homography() {
    // Views a and b see different people (independent draws), so no foot pair
    // is true: whatever a homography fits among them is chance, and the
    // search's must not pay for its 8 parameters (issue 29, short clips).
    let (desc, cams) = cameras();
    let m = GroundModel::default();
    let focal = |c: &Camera| 0.5 * (c.k[(0, 0)] + c.k[(1, 1)]);
    for (a, b) in [(0, 3), (4, 5), (5, 6)] {
        let feet: Vec<FrameFeet> = (0..5)
            .map(|t| {
                let (ba, _) = boxes(&desc, &cams[a], 300 + t, 22);
                let (bb, _) = boxes(&desc, &cams[b], 900 + t, 22);
                FrameFeet { a: Feet::of(&ba, focal(&cams[a])), b: Feet::of(&bb, focal(&cams[b])) }
            })
            .collect();
        let h = truth(&cams[a], &cams[b]);
        let r = refine(&h, &feet, &m, &RefineOptions::default());
        // Not the search's free homography. (The calibration polished where it
        // stands may still drift on chance pairs: issue 29's note.)
        assert_ne!(r.start, Start::Search, "pair ({},{}): the search refined from chance pairs ({} pairs)", a + 1, b + 1, r.pairs);
    }
}
