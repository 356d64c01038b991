//! Degenerate boxes through every method (issue 15.4): boxes of zero size, zero
//! width or height, 1e300 or a billion pixels outside the image, and a trillion
//! pixels large, mixed with ordinary ones, with correspondences in and around
//! them. Every method (M4, M5, geometric with either ground model, with and
//! without refinement, the fixed-G products, fused) associates them without a
//! panic and scores them with numbers in [0, 1]. The CLI side (the box limits,
//! 10,000 frames) is crates/cli/tests/degenerate_scale.rs.

use mvassoc_correspondence::Correspondence;
use mvassoc_datasets::{CameraIndex, Dataset, FrameAnnotations, FrameId, Person};
use mvassoc_geometry::{ImageSize, PixelBox};
use mvassoc_pipeline::method::{Config, GroundKind, GroundSettings, Method, PreparedPair};
use mvassoc_pipeline::pair::PairGeometry;
use std::path::Path;

fn degenerate(k: usize, x: f64, y: f64) -> PixelBox {
    let [xmin, ymin, xmax, ymax] = match k % 7 {
        0 => [x, y, x, y],
        1 => [x, y, x, y + 100.0],
        2 => [x, y, x + 40.0, y],
        3 => [1e300, -1e300, 1e300, -1e300],
        4 => [-1e9, -1e9, -1e9 + 40.0, -1e9 + 120.0],
        5 => [x, y, x + 1e12, y + 1e12],
        _ => [x, y, x + 40.0, y + 120.0],
    };
    PixelBox { xmin, ymin, xmax, ymax }
}

#[test]
fn every_method_scores_degenerate_boxes_with_numbers() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-mini");
    let ds = Dataset::open(&root, None).unwrap();
    let size = ImageSize::new(640, 360);
    let g = PairGeometry::new(&ds, CameraIndex(0), CameraIndex(3), size, 100.0).unwrap();
    let frames: Vec<FrameAnnotations> = (0..12u32)
        .map(|f| FrameAnnotations {
            frame: FrameId(5 * f),
            persons: (0..20usize)
                .map(|i| Person {
                    person_id: i as i64,
                    position_id: 0,
                    boxes: (0..7)
                        .map(|v| {
                            let (x, y) = (((i * 71 + v * 13) % 1800) as f64, ((i * 29 + f as usize * 7) % 900) as f64);
                            Some(degenerate(i + v + f as usize, x, y))
                        })
                        .collect(),
                })
                .collect(),
        })
        .collect();
    // Correspondences on a grid over both images and beyond them (working pixels),
    // and exactly on the box corners at working resolution.
    let corrs: Vec<Vec<Correspondence>> = frames
        .iter()
        .map(|ann| {
            let mut c = Vec::new();
            for k in 0..400 {
                let (x, y) = ((k % 20) as f32 * 36.0 - 20.0, (k / 20) as f32 * 20.0 - 10.0);
                c.push(Correspondence { pa: [x, y], pb: [y * 1.7, x * 0.5], confidence: (k % 10) as f32 / 10.0 });
            }
            let s = 640.0 / 1920.0;
            for p in &ann.persons {
                let (ba, bb) = (p.boxes[0].unwrap(), p.boxes[3].unwrap());
                let w = |v: f64| (s * (v + 0.5) - 0.5) as f32;
                let (pa, pb) = ([w(ba.xmin), w(ba.ymin)], [w(bb.xmax), w(bb.ymax)]);
                // A matcher's points are finite (the 1e300 box's corner is not, in f32).
                if pa.iter().chain(&pb).all(|v| v.is_finite()) {
                    c.push(Correspondence { pa, pb, confidence: 1.0 });
                }
            }
            c
        })
        .collect();
    for (refine, kind) in [(true, GroundKind::Robust), (false, GroundKind::Robust), (true, GroundKind::Fixed)] {
        let ground = GroundSettings { refine, ..Default::default() };
        let p = PreparedPair::new(&ds.description, &g, &frames, Some(&corrs), &ground).unwrap();
        let cfg = Config { ground_kind: kind, ..Default::default() };
        for method in Method::ALL {
            let r = serde_json::to_value(p.evaluate(method, &cfg)).unwrap();
            for k in ["precision", "recall", "f1"] {
                let v = r[k].as_f64().unwrap_or_else(|| panic!("{method} {kind:?} refine={refine}: {k} is not a number: {r}"));
                assert!((0.0..=1.0).contains(&v), "{method}: {k} = {v}");
            }
        }
    }
}
