//! A scene of known 3-D people as upright cylinders on the ground grid, and
//! their WILDTRACK-style boxes in every camera. It gives tests (and the
//! bundled annotation fixture) exact ground truth without any images.

use crate::annotations::Person;
use crate::description::DatasetDescription;
use mvassoc_geometry::{Camera, PixelBox, WorldPoint};
use rand::{Rng, SeedableRng};

/// An upright cylinder standing on the ground (Z = 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylinder {
    /// The annotation's `personID`.
    pub person_id: i64,
    /// Foot position on the ground (X), world units.
    pub x: f64,
    /// Foot position on the ground (Y), world units.
    pub y: f64,
    /// Radius of the cylinder, world units.
    pub radius: f64,
    /// Height of the cylinder (the person), world units.
    pub height: f64,
}

impl Cylinder {
    /// The box the synthetic renderer would draw for this person: the
    /// bottom-centre is the projected ground point under the person (so an
    /// exact ground homography maps feet onto feet), the top the projected
    /// head, the width 0.4 of the height. `None` when the foot is behind the
    /// camera or outside the image, or the box is under 10 px tall.
    pub fn standing_box(&self, cam: &Camera) -> Option<PixelBox> {
        let foot = cam.project(&WorldPoint::new(self.x, self.y, 0.0))?;
        let head = cam.project(&WorldPoint::new(self.x, self.y, self.height))?;
        let h = foot.y - head.y;
        (h > 10.0 && cam.size.contains(&foot)).then_some(PixelBox {
            xmin: foot.x - 0.2 * h,
            xmax: foot.x + 0.2 * h,
            ymin: head.y,
            ymax: foot.y,
        })
    }

    /// The box of the projected cylinder in a camera (from 64 points on each
    /// of the bottom and top circles), unclipped like WILDTRACK's boxes; `None`
    /// when any of it is behind the camera or the box misses the image.
    pub fn project_box(&self, cam: &Camera) -> Option<PixelBox> {
        let mut b = PixelBox { xmin: f64::MAX, ymin: f64::MAX, xmax: f64::MIN, ymax: f64::MIN };
        for k in 0..64 {
            let a = k as f64 * std::f64::consts::TAU / 64.0;
            for z in [0.0, self.height] {
                let p = cam.project(&WorldPoint::new(self.x + self.radius * a.cos(), self.y + self.radius * a.sin(), z))?;
                b.xmin = b.xmin.min(p.x);
                b.ymin = b.ymin.min(p.y);
                b.xmax = b.xmax.max(p.x);
                b.ymax = b.ymax.max(p.y);
            }
        }
        let (w, h) = (cam.size.width as f64, cam.size.height as f64);
        let visible = b.xmax >= 0.0 && b.ymax >= 0.0 && b.xmin <= w - 1.0 && b.ymin <= h - 1.0;
        visible.then_some(b)
    }
}

/// `n` people placed uniformly at random on the grid area, at least
/// `min_separation` apart (world units), with heights 155-195 cm and radius
/// 25 cm, converted to the dataset's unit.
pub fn random_cylinders(desc: &DatasetDescription, n: usize, min_separation: f64, seed: u64) -> Vec<Cylinder> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (x0, y0) = desc.origin;
    let (x1, y1) = (x0 + desc.cell * (desc.grid_cols - 1) as f64, y0 + desc.cell * (desc.grid_rows - 1) as f64);
    let mut out: Vec<Cylinder> = Vec::with_capacity(n);
    let mut tries = 0;
    while out.len() < n && tries < 100_000 {
        tries += 1;
        let (x, y) = (rng.random_range(x0..x1), rng.random_range(y0..y1));
        if out.iter().any(|c| (c.x - x).hypot(c.y - y) < min_separation) {
            continue;
        }
        out.push(Cylinder {
            person_id: out.len() as i64,
            x,
            y,
            radius: desc.cm(25.0),
            height: desc.cm(rng.random_range(155.0..195.0)),
        });
    }
    out
}

/// Annotations of cylinders: a box per camera where it is visible.
pub fn annotate(desc: &DatasetDescription, cameras: &[Camera], people: &[Cylinder]) -> Vec<Person> {
    people
        .iter()
        .map(|c| Person {
            person_id: c.person_id,
            position_id: desc.world_to_position(c.x, c.y).unwrap_or(-1),
            boxes: cameras.iter().map(|cam| c.project_box(cam)).collect(),
        })
        .filter(|p| p.boxes.iter().any(Option::is_some))
        .collect()
}
