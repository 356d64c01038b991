//! The paper's geometry on WILDTRACK's published calibrations, and the
//! geometric association on a scene of known 3-D people.

use mvassoc_assoc::geometric::{evaluate_pair, GeometricParams};
use mvassoc_datasets::scene::{annotate, random_cylinders};
use mvassoc_datasets::{load_cameras, CameraIndex, DatasetDescription, DatasetKind, FrameAnnotations, FrameId};
use mvassoc_geometry::{find_homography, max_transfer_difference, paper_homography, plane_homography, Camera, ImageSize, Pixel};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;

const PAPER_PAIRS: [(usize, usize); 8] = [(1, 4), (1, 6), (1, 7), (2, 3), (4, 7), (5, 6), (5, 7), (6, 7)];

fn calibrations() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-calibrations")
}

fn cameras() -> (DatasetDescription, Vec<Camera>) {
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let cams = load_cameras(&calibrations(), &desc).expect("the 7 WILDTRACK calibrations load");
    (desc, cams)
}

#[test]
fn the_seven_calibrations_load_with_the_published_centres() {
    let (_, cams) = cameras();
    assert_eq!(cams.len(), 7);
    // README: C1 (910,-584,289), C4 (900,-585,277) cm.
    let c1 = cams[0].centre();
    let c4 = cams[3].centre();
    assert!((c1.x - 910.0).abs() < 1.0 && (c1.y + 584.0).abs() < 1.0 && (c1.z - 289.0).abs() < 1.0, "{c1}");
    assert!((c4.x - 900.0).abs() < 1.0 && (c4.y + 585.0).abs() < 1.0 && (c4.z - 277.0).abs() < 1.0, "{c4}");
    for c in &cams {
        assert!(c.centre().z > 100.0, "every camera stands above the ground");
    }
}

#[test]
fn ransac_homography_agrees_with_the_closed_form_on_every_paper_pair() {
    let (desc, cams) = cameras();
    let size = ImageSize::new(1280, 720);
    let grid = desc.grid_points();
    for (a, b) in PAPER_PAIRS {
        let (ca, cb) = (cams[a - 1].scaled_to(size), cams[b - 1].scaled_to(size));
        let exact = plane_homography(&ca, &cb, 100.0).unwrap();
        let fit = paper_homography(&ca, &cb, &grid, 100.0, 10.0).unwrap();
        let d = max_transfer_difference(&fit.homography, &exact, &exact, size, size, 4);
        assert!(d < 0.01, "pair ({a},{b}): {d} px");
        assert!(fit.inlier_count > 100, "pair ({a},{b}) shares {} grid points", fit.inlier_count);
    }
}

#[test]
fn ransac_homography_survives_thirty_percent_outliers() {
    let (desc, cams) = cameras();
    let size = ImageSize::new(1280, 720);
    let grid = desc.grid_points();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for (a, b) in PAPER_PAIRS {
        let (ca, cb) = (cams[a - 1].scaled_to(size), cams[b - 1].scaled_to(size));
        let exact = plane_homography(&ca, &cb, 100.0).unwrap();
        // A subsample of the visible grid points, 30% replaced by outliers.
        let (mut src, mut dst) = (Vec::new(), Vec::new());
        for g in grid.iter().step_by(97) {
            let w = mvassoc_geometry::WorldPoint::new(g.x, g.y, 100.0);
            if let (Some(p), Some(q)) = (ca.project(&w), cb.project(&w)) {
                if size.contains(&p) && size.contains(&q) {
                    src.push(p);
                    dst.push(q);
                }
            }
        }
        let n = src.len();
        assert!(n > 50, "pair ({a},{b}): {n} points");
        for d in dst.iter_mut() {
            if rng.random::<f64>() < 0.3 {
                *d = Pixel::new(rng.random_range(0.0..1280.0), rng.random_range(0.0..720.0));
            }
        }
        let fit = find_homography(&src, &dst, 10.0).unwrap();
        let d = max_transfer_difference(&fit.homography, &exact, &exact, size, size, 4);
        assert!(d < 0.5, "pair ({a},{b}): {d} px with outliers");
    }
}

#[test]
fn views_that_share_nothing_are_a_clear_error() {
    let (_, cams) = cameras();
    // A grid far outside every view.
    let far: Vec<_> = (0..100).map(|i| mvassoc_geometry::WorldPoint::new(1e6 + i as f64, 1e6, 0.0)).collect();
    let e = paper_homography(&cams[0], &cams[1], &far, 100.0, 10.0).unwrap_err().to_string();
    assert!(e.contains("do not overlap"), "{e}");
}

/// 40 frames of 20 cylinders each, placed at random on the grid.
fn cylinder_frames(desc: &DatasetDescription, cams: &[Camera]) -> Vec<FrameAnnotations> {
    (0..40)
        .map(|f| {
            let people = random_cylinders(desc, 20, 100.0, 1000 + f);
            FrameAnnotations { frame: FrameId(5 * f as u32), persons: annotate(desc, cams, &people) }
        })
        .collect()
}

#[test]
fn geometric_association_on_known_cylinders() {
    let (desc, cams) = cameras();
    let frames = cylinder_frames(&desc, &cams);
    // Some people are visible in one view only, so the gate matters.
    let one_view_only = frames
        .iter()
        .flat_map(|f| &f.persons)
        .filter(|p| p.boxes.iter().filter(|b| b.is_some()).count() == 1)
        .count();
    assert!(one_view_only > 0);
    for (a, b) in PAPER_PAIRS {
        let pair = (CameraIndex::from_one_based(a).unwrap(), CameraIndex::from_one_based(b).unwrap());
        let r = evaluate_pair(&desc, &cams, &frames, pair, GeometricParams::default());
        assert!(r.scores.tp > 0, "pair ({a},{b}) has people in common");
        if (a, b) == (1, 4) {
            assert_eq!(r.scores.f1, 1.0, "pair (1,4): {r:?}");
        }
        assert!(r.scores.f1 >= 0.97, "pair ({a},{b}): F1 {} (tp {} fp {} fn {})", r.scores.f1, r.scores.tp, r.scores.fp, r.scores.fn_);
    }
}
