//! A simulated person detector for the embedded dataset (`mvassoc synth
//! --detections`): what a real detector gives instead of ground truth, so
//! the product can be scored end to end (docs/METHOD.md §5.2). Per view and
//! frame, from the renderer's per-pixel person ids:
//!
//! - a person's box is, with [`BoxExtent::Visible`] (`detections/`), the
//!   bounding box of their *visible* pixels (cut by occluders and the image
//!   border, as a detector trained on visible-part boxes, e.g. COCO's, sees
//!   them); with [`BoxExtent::FullBody`] (`detections_full_body/`), the whole
//!   body's box, occluded parts included and reaching past the image border
//!   as the annotations do (what detectors trained on full-body annotations
//!   give: CrowdHuman's, MOT17's, WILDTRACK's own), its edges less certain
//!   the more of the body is hidden. Each edge is then moved by a Gaussian of
//!   [`DetectorModel::jitter`] times the box height (for a full-body box,
//!   times 1 + 2 x the hidden fraction);
//! - a person is missed with probability [`DetectorModel::miss_hidden`] when
//!   less than [`DetectorModel::min_visible`] of their body shows or the
//!   visible box is under [`DetectorModel::min_height_px`] pixels tall, else
//!   with [`DetectorModel::miss`];
//! - false alarms: a Poisson number (mean [`DetectorModel::false_alarms`]) of
//!   person-shaped boxes standing on background structure (non-sky pixels
//!   that show no person), at a size a person would have there;
//! - confidence grows with the visible fraction and the size, plus noise.
//!
//! Deterministic per (seed, camera, frame).

use crate::render::ViewRender;
use mvassoc_geometry::PixelBox;
use rand::{Rng, SeedableRng};
use std::fmt::Write as _;

/// Which extent of a person the simulated detector boxes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BoxExtent {
    /// The visible part: cut by occluders and the image border.
    #[default]
    Visible,
    /// The whole body, occluded parts included (amodal), and reaching past
    /// the image border as the annotation box does.
    FullBody,
}

impl BoxExtent {
    /// How reports name the kind of detector that boxes this extent.
    pub fn label(self) -> &'static str {
        match self {
            BoxExtent::Visible => "visible-part",
            BoxExtent::FullBody => "full-body",
        }
    }
}

/// The detector's parameters (the defaults are those `synth --detections` uses).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectorModel {
    /// Which extent of a person is boxed.
    pub extent: BoxExtent,
    /// Standard deviation of each box edge, as a fraction of the box height.
    pub jitter: f64,
    /// Probability of missing a clearly visible person.
    pub miss: f64,
    /// Probability of missing a mostly hidden or very small person.
    pub miss_hidden: f64,
    /// Visible fraction below which a person counts as mostly hidden.
    pub min_visible: f64,
    /// Visible box height (pixels at the written size) below which a person is very small.
    pub min_height_px: f64,
    /// Mean number of false alarms per view and frame.
    pub false_alarms: f64,
}

impl Default for DetectorModel {
    fn default() -> Self {
        Self { extent: BoxExtent::Visible, jitter: 0.03, miss: 0.02, miss_hidden: 0.8, min_visible: 0.35, min_height_px: 30.0, false_alarms: 0.5 }
    }
}

/// One simulated detection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimDetection {
    /// The box, pixels at the written size.
    pub bbox: PixelBox,
    /// Confidence in (0, 1].
    pub confidence: f64,
    /// The person (index into the scene's people, which is also its
    /// personID) whose pixels the box was drawn round; `None` for a false
    /// alarm. Never in the detector's output: only in the sources file.
    pub person: Option<usize>,
}

/// A standard normal draw (Box-Muller; `rand` alone has no normal
/// distribution and one draw per box edge does not justify `rand_distr`).
fn normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A Poisson draw by inversion (small means only).
fn poisson(rng: &mut impl Rng, mean: f64) -> usize {
    let (l, mut k, mut p) = ((-mean).exp(), 0usize, 1.0);
    loop {
        p *= rng.random::<f64>();
        if p <= l || k > 50 {
            return k;
        }
        k += 1;
    }
}

/// The detections of one rendered view (rendered with buffers). `heights`
/// gives the height in pixels of a person whose feet stand on pixel (x, y)
/// (for the false alarms; `None` above the horizon). `body_boxes` gives
/// each person's whole-body box in this view, before visibility (the
/// annotation box; used with [`BoxExtent::FullBody`]).
#[allow(clippy::too_many_arguments)]
pub fn detect(
    view: &ViewRender,
    body_boxes: &[Option<PixelBox>],
    width: u32,
    height: u32,
    people: usize,
    heights: &dyn Fn(f64, f64) -> Option<f64>,
    model: &DetectorModel,
    seed: u64,
) -> Vec<SimDetection> {
    let ids = view.person_ids.as_ref().expect("the view was rendered with buffers");
    let depth = view.depth.as_ref().expect("the view was rendered with buffers");
    let (w, h) = (width as usize, height as usize);
    let mut rect: Vec<Option<(usize, usize, usize, usize)>> = vec![None; people];
    for y in 0..h {
        for x in 0..w {
            let id = ids[y * w + x];
            if id >= 0 && (id as usize) < people {
                let r = rect[id as usize].get_or_insert((x, y, x, y));
                r.0 = r.0.min(x);
                r.1 = r.1.min(y);
                r.2 = r.2.max(x);
                r.3 = r.3.max(y);
            }
        }
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let clip = |b: PixelBox| PixelBox {
        xmin: b.xmin.clamp(0.0, w as f64 - 2.0),
        ymin: b.ymin.clamp(0.0, h as f64 - 2.0),
        xmax: b.xmax.clamp(1.0, w as f64 - 1.0),
        ymax: b.ymax.clamp(1.0, h as f64 - 1.0),
    };
    let mut out = Vec::new();
    for (i, r) in rect.iter().enumerate() {
        let Some((x0, y0, x1, y1)) = *r else { continue };
        let visible = view.visible_pixels[i] as f64 / (view.unoccluded_pixels[i] as f64).max(1.0);
        let bh = (y1 - y0 + 1) as f64;
        let hidden = visible < model.min_visible || bh < model.min_height_px;
        let p_miss = if hidden { model.miss_hidden } else { model.miss };
        // Every draw happens whether or not the person is kept, so one
        // person's fate does not shift the next person's random numbers.
        let (u, n): (f64, [f64; 5]) = (rng.random(), [normal(&mut rng), normal(&mut rng), normal(&mut rng), normal(&mut rng), normal(&mut rng)]);
        if u < p_miss {
            continue;
        }
        let (raw, s) = match (model.extent, body_boxes.get(i).copied().flatten()) {
            (BoxExtent::FullBody, Some(body)) => {
                let hidden = (1.0 - visible).clamp(0.0, 1.0);
                (body, model.jitter * (body.ymax - body.ymin) * (1.0 + 2.0 * hidden))
            }
            _ => (PixelBox { xmin: x0 as f64, ymin: y0 as f64, xmax: x1 as f64 + 1.0, ymax: y1 as f64 + 1.0 }, model.jitter * bh),
        };
        let moved = PixelBox { xmin: raw.xmin + s * n[0], ymin: raw.ymin + s * n[1], xmax: raw.xmax + s * n[2], ymax: raw.ymax + s * n[3] };
        // A full-body box may reach past the image border, as the
        // annotations do and as full-body detectors predict.
        let b = if model.extent == BoxExtent::FullBody { moved } else { clip(moved) };
        if b.xmax - b.xmin < 2.0 || b.ymax - b.ymin < 2.0 {
            continue;
        }
        let confidence = (0.35 + 0.55 * visible.min(1.0) * (bh / 150.0).min(1.0) + 0.08 * n[4]).clamp(0.05, 1.0);
        out.push(SimDetection { bbox: b, confidence, person: Some(i) });
    }
    for _ in 0..poisson(&mut rng, model.false_alarms) {
        // A background pixel that is not sky, where a person could stand.
        for _ in 0..20 {
            let (x, y) = (rng.random_range(0..w), rng.random_range(h / 3..h));
            let k = y * w + x;
            if ids[k] >= 0 || !depth[k].is_finite() {
                continue;
            }
            let Some(ph) = heights(x as f64, y as f64).filter(|ph| *ph >= model.min_height_px) else { continue };
            let b = clip(PixelBox { xmin: x as f64 - 0.2 * ph, xmax: x as f64 + 0.2 * ph, ymin: y as f64 - ph, ymax: y as f64 });
            if b.xmax - b.xmin >= 2.0 && b.ymax - b.ymin >= 2.0 {
                out.push(SimDetection { bbox: b, confidence: rng.random_range(0.2..0.7), person: None });
            }
            break;
        }
    }
    out
}

/// MOTChallenge lines (`frame,-1,x,y,w,h,conf,-1,-1,-1`) of one frame's detections.
pub fn mot_lines(frame: u32, dets: &[SimDetection]) -> String {
    lines(frame, dets, |_| -1)
}

/// The same lines with the simulated person's personID in the id column (-1
/// for a false alarm): what a correct association of these detections pairs
/// (`sources/` beside the detections; `mvassoc associate` scores it).
pub fn source_lines(frame: u32, dets: &[SimDetection]) -> String {
    lines(frame, dets, |d| d.person.map_or(-1, |p| p as i64))
}

fn lines(frame: u32, dets: &[SimDetection], id: impl Fn(&SimDetection) -> i64) -> String {
    let mut s = String::new();
    for d in dets {
        let b = d.bbox;
        let _ = writeln!(
            s,
            "{frame},{},{:.2},{:.2},{:.2},{:.2},{:.3},-1,-1,-1",
            id(d),
            b.xmin,
            b.ymin,
            b.xmax - b.xmin,
            b.ymax - b.ymin,
            d.confidence
        );
    }
    s
}
