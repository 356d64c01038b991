//! The ray caster: one ray per pixel against the ground plane, the
//! enclosure's facades, the street furniture and the people (analytic
//! vertical cylinders, elliptic cylinders and spheres), nearest hit wins.
//! People and blocks are culled per view by their projected bounding
//! rectangles, so a pixel only tests the few bodies that can cover it.
//!
//! Shading: Lambertian light from one sun direction plus ambient light, cast
//! shadows of people on the ground, then per-camera gain, white balance,
//! vignetting and seeded sensor noise.
//!
//! People drawn as meshes ([`crate::raster`], the MakeHuman bodies) are not
//! ray-cast: their triangles are rasterised band by band with four samples
//! per pixel, each sample kept where it is nearer than the set on the
//! pixel's ray, and blended with the set's colour before the photometry.

use crate::raster::{BandSamples, MeshActor, ViewMeshes, NO_SAMPLE, SAMPLE_OFFSETS, SS};
use crate::scene::{Look, Pattern, Pose, Scene, Set};
use std::sync::Arc;
use crate::texture::{floorf, hash3, mix, noise2, noise3, scale, unit};
use image::RgbImage;
use mvassoc_geometry::{Camera, WorldPoint};
use nalgebra::Vector3;
use rayon::prelude::*;

/// What the renderer gives for one view.
#[derive(Clone, Debug)]
pub struct ViewRender {
    pub rgb: RgbImage,
    /// Per pixel (row-major), the index of the person seen there (the
    /// scene's person index, which is also its `personID`), or -1. Only when asked for.
    pub person_ids: Option<Vec<i32>>,
    /// Per pixel, the depth (camera-frame Z, cm) of the nearest surface,
    /// `f32::INFINITY` for sky. Only when asked for.
    pub depth: Option<Vec<f32>>,
    /// Per person, how many pixels show that person (after occlusion).
    pub visible_pixels: Vec<u32>,
    /// Per person, how many pixels of the image the body would cover with
    /// nothing in front of it.
    pub unoccluded_pixels: Vec<u32>,
}

/// Photometric differences between cameras.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Photometry {
    pub gain: f32,
    pub white_balance: [f32; 3],
    pub vignetting: f32,
    /// Standard deviation of the sensor noise, in 8-bit levels.
    pub noise_sigma: f32,
    /// Seed of this camera's noise (combine with the frame).
    pub noise_seed: u32,
}

impl Photometry {
    /// Camera `c`'s photometry for a scene seed.
    pub fn for_camera(seed: u64, c: usize) -> Self {
        let h = |k: i32| unit(hash3(c as i32, k, (seed >> 32) as i32, seed as u32 ^ 0x9e37_79b9));
        Self {
            gain: 0.88 + 0.24 * h(1),
            white_balance: [0.93 + 0.14 * h(2), 1.0, 0.93 + 0.14 * h(3)],
            vignetting: 0.15 + 0.2 * h(4),
            noise_sigma: 1.8 + 1.4 * h(5),
            noise_seed: hash3(c as i32, 77, 0, seed as u32 ^ (seed >> 32) as u32),
        }
    }
}

/// An axis-aligned rectangle with inclusive bounds: the culling rectangles in pixels
/// (`Rect<i32>`) and the shadows' boxes on the ground (`Rect<f64>`, world units).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rect<T> {
    x0: T,
    y0: T,
    x1: T,
    y1: T,
}

impl<T: PartialOrd> Rect<T> {
    /// Whether row `y` crosses the rectangle.
    #[inline]
    fn spans_row(&self, y: T) -> bool {
        y >= self.y0 && y <= self.y1
    }
    /// Whether `(x, y)` lies outside. Written as the comparisons the renderer always made, so
    /// that a NaN coordinate is not excluded and the images stay bit-identical.
    #[inline]
    fn excludes(&self, x: T, y: T) -> bool {
        x < self.x0 || x > self.x1 || y < self.y0 || y > self.y1
    }
}

/// A person at one frame, in world coordinates.
#[derive(Clone, Debug)]
pub struct Actor<'a> {
    pub look: &'a Look,
    pub cx: f64,
    pub cy: f64,
    /// Forward (walking) and lateral (to the left) unit vectors.
    pub fwd: (f64, f64),
    pub lat: (f64, f64),
    legs: [(f64, f64); 2],
    arms: [(f64, f64); 2],
    arm_z0: f64,
    bound_r: f64,
    /// Shadow capsule on the ground: from the foot to `shadow_end`.
    shadow_end: (f64, f64),
    shadow_r: f64,
    shadow_box: Rect<f64>,
    /// When set, the person is this mesh: drawn, boxed and shadowed by it
    /// (the look's primitives are unused).
    pub mesh: Option<Arc<MeshActor>>,
}

impl<'a> Actor<'a> {
    pub fn new(look: &'a Look, pose: &Pose, sun: &[f64; 3]) -> Self {
        let fwd = (pose.heading.cos(), pose.heading.sin());
        let lat = (-fwd.1, fwd.0);
        let swing = pose.phase.sin() * look.stride;
        let at = |l: f64, f: f64| (pose.x + lat.0 * l + fwd.0 * f, pose.y + lat.1 * l + fwd.1 * f);
        let legs = [at(look.leg_offset, swing), at(-look.leg_offset, -swing)];
        let arm_l = look.torso_a + look.arm_r + 0.5;
        let arms = [at(arm_l, -0.6 * swing), at(-arm_l, 0.6 * swing)];
        let sz = sun[2].max(0.2);
        let h = look.height * 0.97;
        let shadow_end = (pose.x - sun[0] / sz * h, pose.y - sun[1] / sz * h);
        let shadow_r = look.torso_a * 0.95;
        let shadow_box = Rect {
            x0: pose.x.min(shadow_end.0) - shadow_r,
            y0: pose.y.min(shadow_end.1) - shadow_r,
            x1: pose.x.max(shadow_end.0) + shadow_r,
            y1: pose.y.max(shadow_end.1) + shadow_r,
        };
        Self {
            look,
            cx: pose.x,
            cy: pose.y,
            fwd,
            lat,
            legs,
            arms,
            arm_z0: look.leg_top + 0.02 * look.height,
            bound_r: look.bound_radius(),
            shadow_end,
            shadow_r,
            shadow_box,
            mesh: None,
        }
    }

    /// A person drawn as `mesh` (posed for this frame at the pose's place).
    pub fn with_mesh(look: &'a Look, pose: &Pose, sun: &[f64; 3], mesh: Arc<MeshActor>) -> Self {
        let mut a = Self::new(look, pose, sun);
        let (x0, y0, x1, y1) = mesh.shadow.extent();
        a.shadow_box = Rect { x0, y0, x1, y1 };
        a.mesh = Some(mesh);
        a
    }

    /// The foot point: the body axis on the ground.
    pub fn foot(&self) -> WorldPoint {
        match &self.mesh {
            Some(m) => m.foot,
            None => WorldPoint::new(self.cx, self.cy, 0.0),
        }
    }

    /// Points on the body's outline (for boxes): circles at the ends of every
    /// limb and of the torso, and a dense set on the head.
    pub fn outline_points(&self) -> Vec<WorldPoint> {
        let l = self.look;
        let mut pts = Vec::with_capacity(400);
        let circle = |pts: &mut Vec<WorldPoint>, (x, y): (f64, f64), r: f64, z: f64, n: usize| {
            for k in 0..n {
                let a = k as f64 * std::f64::consts::TAU / n as f64;
                pts.push(WorldPoint::new(x + r * a.cos(), y + r * a.sin(), z));
            }
        };
        for &leg in &self.legs {
            circle(&mut pts, leg, l.leg_r, 0.0, 16);
            circle(&mut pts, leg, l.leg_r, l.leg_top, 16);
        }
        for &arm in &self.arms {
            circle(&mut pts, arm, l.arm_r, self.arm_z0, 12);
            circle(&mut pts, arm, l.arm_r, l.torso_top, 12);
        }
        for z in [l.leg_top, l.torso_top] {
            for k in 0..32 {
                let a = k as f64 * std::f64::consts::TAU / 32.0;
                let (u, v) = (l.torso_a * a.cos(), l.torso_b * a.sin());
                pts.push(WorldPoint::new(
                    self.cx + self.lat.0 * u + self.fwd.0 * v,
                    self.cy + self.lat.1 * u + self.fwd.1 * v,
                    z,
                ));
            }
        }
        let hz = l.height - l.head_r;
        for i in 0..=12 {
            let th = i as f64 * std::f64::consts::PI / 12.0;
            for k in 0..24 {
                let a = k as f64 * std::f64::consts::TAU / 24.0;
                pts.push(WorldPoint::new(
                    self.cx + l.head_r * th.sin() * a.cos(),
                    self.cy + l.head_r * th.sin() * a.sin(),
                    hz + l.head_r * th.cos(),
                ));
            }
        }
        pts
    }

    /// Points that bound the whole body (for culling rectangles).
    fn bound_points(&self) -> Vec<WorldPoint> {
        if let Some(m) = &self.mesh {
            let (mut lo, mut hi) = (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN));
            for p in m.drawn_vertices() {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
            return (0..8).map(|i| WorldPoint::new(if i & 1 == 0 { lo.x } else { hi.x }, if i & 2 == 0 { lo.y } else { hi.y }, if i & 4 == 0 { lo.z } else { hi.z })).collect();
        }
        let r = self.bound_r + 2.0;
        let mut v = Vec::with_capacity(32);
        for k in 0..16 {
            let a = k as f64 * std::f64::consts::TAU / 16.0;
            // Circumscribed polygon: radius / cos(pi / 16).
            let rr = r / (std::f64::consts::PI / 16.0).cos();
            for z in [0.0, self.look.height + 1.0] {
                v.push(WorldPoint::new(self.cx + rr * a.cos(), self.cy + rr * a.sin(), z));
            }
        }
        v
    }

    /// Nearest hit of a ray `o + t d` (t > 0) with the body: `(t, part, normal)`.
    /// Parts: 0 leg, 1 arm, 2 torso side, 3 torso top (shoulders), 4 head.
    #[inline]
    fn intersect(&self, o: &Vector3<f64>, d: &Vector3<f64>, axy: f64) -> Option<(f64, u8, Vector3<f64>)> {
        let l = self.look;
        // Bounding cylinder first.
        let (ox, oy) = (o.x - self.cx, o.y - self.cy);
        let b = ox * d.x + oy * d.y;
        let c = ox * ox + oy * oy - self.bound_r * self.bound_r;
        if b * b - axy * c < 0.0 {
            return None;
        }
        let mut best: Option<(f64, u8, Vector3<f64>)> = None;
        let mut consider = |t: f64, part: u8, n: Vector3<f64>| {
            if t > 1e-3 && best.is_none_or(|(bt, _, _)| t < bt) {
                best = Some((t, part, n));
            }
        };
        let vcyl = |(x, y): (f64, f64), r: f64, z0: f64, z1: f64| -> Option<(f64, Vector3<f64>)> {
            let (ox, oy) = (o.x - x, o.y - y);
            let b = ox * d.x + oy * d.y;
            let c = ox * ox + oy * oy - r * r;
            let disc = b * b - axy * c;
            if disc < 0.0 {
                return None;
            }
            let t = (-b - disc.sqrt()) / axy;
            let z = o.z + t * d.z;
            if z < z0 || z > z1 {
                return None;
            }
            Some((t, Vector3::new((ox + t * d.x) / r, (oy + t * d.y) / r, 0.0)))
        };
        for &leg in &self.legs {
            if let Some((t, n)) = vcyl(leg, l.leg_r, 0.0, l.leg_top + 2.0) {
                consider(t, 0, n);
            }
        }
        for &arm in &self.arms {
            if let Some((t, n)) = vcyl(arm, l.arm_r, self.arm_z0, l.torso_top - 1.0) {
                consider(t, 1, n);
            }
        }
        // Torso: elliptic cylinder in the body frame, plus its top.
        {
            let (la, lb) = (l.torso_a, l.torso_b);
            let ou = (ox * self.lat.0 + oy * self.lat.1) / la;
            let ov = (ox * self.fwd.0 + oy * self.fwd.1) / lb;
            let du = (d.x * self.lat.0 + d.y * self.lat.1) / la;
            let dv = (d.x * self.fwd.0 + d.y * self.fwd.1) / lb;
            let a2 = du * du + dv * dv;
            let b2 = ou * du + ov * dv;
            let c2 = ou * ou + ov * ov - 1.0;
            let disc = b2 * b2 - a2 * c2;
            if disc >= 0.0 && a2 > 1e-12 {
                let t = (-b2 - disc.sqrt()) / a2;
                let z = o.z + t * d.z;
                if z >= l.leg_top && z <= l.torso_top {
                    let (pu, pv) = (ou + t * du, ov + t * dv);
                    // Normal of the ellipse (u/a^2, v/b^2) in world axes.
                    let (nu, nv) = (pu / la, pv / lb);
                    let n = Vector3::new(nu * self.lat.0 + nv * self.fwd.0, nu * self.lat.1 + nv * self.fwd.1, 0.0);
                    consider(t, 2, n.normalize());
                } else if z > l.torso_top && d.z < 0.0 {
                    let t = (l.torso_top - o.z) / d.z;
                    let (pu, pv) = (ou + t * du, ov + t * dv);
                    if pu * pu + pv * pv <= 1.0 {
                        consider(t, 3, Vector3::z());
                    }
                }
            }
        }
        // Head.
        {
            let hz = l.height - l.head_r;
            let oc = Vector3::new(ox, oy, o.z - hz);
            let dd = axy + d.z * d.z;
            let b = oc.dot(d);
            let c = oc.norm_squared() - l.head_r * l.head_r;
            let disc = b * b - dd * c;
            if disc >= 0.0 {
                let t = (-b - disc.sqrt()) / dd;
                consider(t, 4, (oc + d * t) / l.head_r);
            }
        }
        best
    }

    /// Whether the ground point (x, y) lies in this person's shadow.
    #[inline]
    fn shadows(&self, x: f64, y: f64) -> bool {
        if self.shadow_box.excludes(x, y) {
            return false;
        }
        if let Some(m) = &self.mesh {
            return m.shadow.covers(x, y);
        }
        let (ex, ey) = (self.shadow_end.0 - self.cx, self.shadow_end.1 - self.cy);
        let (px, py) = (x - self.cx, y - self.cy);
        let len2 = ex * ex + ey * ey;
        let s = if len2 > 0.0 { ((px * ex + py * ey) / len2).clamp(0.0, 1.0) } else { 0.0 };
        // Narrower towards the head's end, like a body's shadow.
        let r = self.shadow_r * (1.0 - 0.45 * s);
        let (qx, qy) = (px - s * ex, py - s * ey);
        qx * qx + qy * qy < r * r
    }

    /// The albedo of a body point (world `p`, world normal `n`, part).
    fn albedo(&self, part: u8, p: &Vector3<f64>, n: &Vector3<f64>) -> [f32; 3] {
        let l = self.look;
        let (rx, ry) = (p.x - self.cx, p.y - self.cy);
        // The body's own surface coordinates: lateral, forward, height.
        let bu = rx * self.lat.0 + ry * self.lat.1;
        let bv = rx * self.fwd.0 + ry * self.fwd.1;
        let z = p.z;
        let fine = noise3(bu as f32 * 0.45, bv as f32 * 0.45, z as f32 * 0.45, l.tex_seed);
        let weave = 0.9 + 0.2 * fine;
        let base = match part {
            0 => {
                if z < 7.0 {
                    l.shoes
                } else {
                    // Trousers with a crease-like shading along the legs.
                    let k = 0.9 + 0.15 * noise2(bu as f32 * 0.2, z as f32 * 0.05, l.tex_seed ^ 5);
                    scale(l.trousers, k)
                }
            }
            1 => {
                if z < l.sleeve_end {
                    l.skin
                } else {
                    l.shirt
                }
            }
            2 | 3 => {
                let frac = ((z - l.leg_top) / (l.torso_top - l.leg_top)) as f32;
                match l.pattern {
                    Pattern::Plain => l.shirt,
                    Pattern::Stripes(p) => {
                        if fract(z as f32 / p) < 0.5 {
                            l.shirt
                        } else {
                            l.shirt2
                        }
                    }
                    Pattern::Checks(p) => {
                        let a = floorf(z as f32 / p) as i32 + floorf((bu + bv) as f32 / p) as i32;
                        if a.rem_euclid(2) == 0 {
                            l.shirt
                        } else {
                            l.shirt2
                        }
                    }
                    Pattern::TwoTone(f) => {
                        if frac > f {
                            l.shirt2
                        } else {
                            l.shirt
                        }
                    }
                    Pattern::Logo => {
                        if bv > 0.0 && bu.abs() < 0.45 * l.torso_a && (0.5..0.8).contains(&frac) {
                            l.shirt2
                        } else {
                            l.shirt
                        }
                    }
                    Pattern::Halves => {
                        if bu > 0.0 {
                            l.shirt
                        } else {
                            l.shirt2
                        }
                    }
                    Pattern::OpenJacket => {
                        if bv > 0.0 && bu.abs() < 0.25 * l.torso_a {
                            l.shirt2
                        } else {
                            l.shirt
                        }
                    }
                }
            }
            _ => {
                // Head: hair on top and at the back, face in front.
                let back = n.x * self.fwd.0 + n.y * self.fwd.1;
                if n.z > 0.45 || (back < -0.15 && n.z > -0.55) {
                    scale(l.hair, 0.85 + 0.3 * noise3(bu as f32, bv as f32, z as f32, l.tex_seed ^ 9))
                } else {
                    l.skin
                }
            }
        };
        scale(base, weave)
    }
}

/// Ground albedo at world (x, y); `fp` is the pixel footprint (cm) used to
/// fade detail that a pixel cannot resolve.
fn ground_albedo(x: f64, y: f64, fp: f32) -> [f32; 3] {
    let paved = x > crate::scene::GRID_X.0 - 400.0
        && x < crate::scene::GRID_X.1 + 400.0
        && y > crate::scene::GRID_Y.0 - 400.0
        && y < crate::scene::GRID_Y.1 + 400.0;
    let (xf, yf) = (x as f32, y as f32);
    let large = noise2(xf * (1.0 / 450.0), yf * (1.0 / 450.0), 11);
    let fine_w = (6.0 / fp).min(1.0);
    let fine = if fine_w > 0.05 { (noise2(xf * 0.35, yf * 0.35, 12) - 0.5) * fine_w } else { 0.0 };
    let mid_w = (40.0 / fp).min(1.0);
    let mid = if mid_w > 0.05 { (noise2(xf * (1.0 / 18.0), yf * (1.0 / 18.0), 13) - 0.5) * mid_w } else { 0.0 };
    if paved {
        // Running-bond pavers, 60 x 30 cm, each slightly different.
        let (tw, th) = (60.0f32, 30.0f32);
        let row = floorf(yf / th);
        let off = if (row as i32) & 1 == 1 { tw * 0.5 } else { 0.0 };
        let col = floorf((xf + off) / tw);
        let (lx, ly) = ((xf + off) - col * tw, yf - row * th);
        let edge = lx.min(tw - lx).min(ly).min(th - ly);
        let h = hash3(col as i32, row as i32, 1, 21);
        let tint = 0.85 + 0.3 * unit(h);
        let warm = unit(h.rotate_left(11)) * 0.08;
        let zone = large;
        let mut c = [
            (0.55 + 0.12 * zone + warm) * tint,
            (0.52 + 0.08 * zone) * tint,
            (0.47 + 0.02 * zone - warm * 0.5) * tint,
        ];
        // A darker zone pattern of tiles (decorative bands), for large-scale structure.
        if (col as i32).rem_euclid(9) == 0 || (row as i32).rem_euclid(16) == 0 {
            c = scale(c, 0.72);
        }
        c = scale(c, 1.0 + 0.22 * fine + 0.1 * mid);
        let hw = 0.9f32;
        let band = hw.max(0.5 * fp);
        if edge < band {
            let k = (hw / band).min(1.0);
            c = mix(c, [0.25, 0.24, 0.22], 0.8 * k);
        }
        c
    } else {
        // Asphalt with painted stripes.
        let g = 0.22 + 0.06 * large + 0.12 * fine + 0.05 * mid;
        let mut c = [g, g, g * 1.03];
        let stripe = fract(xf / 250.0) < 0.06 && fract(yf / 900.0) < 0.5;
        if stripe {
            c = mix(c, [0.8, 0.8, 0.75], 0.85);
        }
        c
    }
}

fn facade_albedo(f: &crate::scene::Facade, s: f64, z: f64, wall: usize) -> [f32; 3] {
    let ls = s - f.s0;
    let bay = floorf((ls / f.bay) as f32) as f64;
    let fl = floorf((z / f.floor) as f32) as f64;
    let (bx, bz) = ((ls - bay * f.bay) / f.bay, (z - fl * f.floor) / f.floor);
    let (sf, zf) = (s as f32, z as f32);
    let grain = 0.9 + 0.2 * noise2(sf * 0.3, zf * 0.3, 31 + wall as u32);
    let big = 0.92 + 0.16 * noise2(sf * 0.01, zf * 0.01, 32 + wall as u32);
    let mut c = scale(f.colour, grain * big);
    let top = f.height - z < 45.0;
    if top {
        return scale(c, 0.65);
    }
    let window = if fl < 1.0 {
        (0.08..0.92).contains(&bx) && (0.12..0.82).contains(&bz)
    } else {
        (0.25..0.75).contains(&bx) && (0.3..0.8).contains(&bz)
    };
    if window && z < f.height - 80.0 {
        let h = hash3(bay as i32, fl as i32, wall as i32, 41);
        let lit = 0.7 + 0.6 * unit(h);
        c = scale(f.window, lit);
        // Window frame bars.
        if (bx - 0.5).abs() < 0.012 || (bz - 0.55).abs() < 0.01 {
            c = [0.75, 0.75, 0.72];
        }
    } else if fl >= 1.0 && bz < 0.06 {
        c = scale(c, 0.8); // floor ledges
    }
    c
}

#[inline]
fn fract(x: f32) -> f32 {
    x - floorf(x)
}

fn sky(d: &Vector3<f64>) -> [f32; 3] {
    let up = (d.z / d.norm()).clamp(-1.0, 1.0) as f32;
    let t = up.max(0.0).sqrt();
    mix([0.85, 0.88, 0.92], [0.35, 0.55, 0.85], t)
}

enum Hit {
    Sky,
    Ground,
    Wall(usize, usize),
    Block(usize, Vector3<f64>),
    Person(usize, u8, Vector3<f64>),
}

/// Everything a view needs for one frame.
struct ViewSetup<'a> {
    set: &'a Set,
    actors: &'a [Actor<'a>],
    /// Culling rectangles in pixels: a pixel outside one needs no test of its object.
    person_rects: Vec<Option<Rect<i32>>>,
    block_rects: Vec<Option<Rect<i32>>>,
    /// Culling rectangles of the people's shadows on the ground.
    shadow_rects: Vec<Option<Rect<i32>>>,
    o: Vector3<f64>,
    m0: Vector3<f64>,
    m1: Vector3<f64>,
    m2: Vector3<f64>,
    focal: f64,
    sun: Vector3<f64>,
    /// The mesh actors (by actor index) and their triangles in this view.
    meshes: Vec<Option<&'a MeshActor>>,
    view_meshes: Option<ViewMeshes>,
}

/// The pixels `pts` project into, grown by 2 and clipped to the image (`None`: off-image).
fn rect_of(cam: &Camera, pts: &[WorldPoint]) -> Option<Rect<i32>> {
    let (w, h) = (cam.size.width as i32, cam.size.height as i32);
    let mut r = Rect { x0: f64::MAX, y0: f64::MAX, x1: f64::MIN, y1: f64::MIN };
    for p in pts {
        if cam.depth(p) < 1.0 {
            // Reaches behind the camera: test it everywhere.
            return Some(Rect { x0: 0, y0: 0, x1: w - 1, y1: h - 1 });
        }
        let q = cam.project(p)?;
        r.x0 = r.x0.min(q.x);
        r.x1 = r.x1.max(q.x);
        r.y0 = r.y0.min(q.y);
        r.y1 = r.y1.max(q.y);
    }
    let x0 = (r.x0.floor() as i64 - 2).max(0);
    let x1 = (r.x1.ceil() as i64 + 2).min(w as i64 - 1);
    let y0 = (r.y0.floor() as i64 - 2).max(0);
    let y1 = (r.y1.ceil() as i64 + 2).min(h as i64 - 1);
    (x0 <= x1 && y0 <= y1).then_some(Rect { x0: x0 as i32, y0: y0 as i32, x1: x1 as i32, y1: y1 as i32 })
}

/// The actors of one frame of a scene.
pub fn actors_at<'a>(scene: &'a Scene, frame: usize) -> Vec<Actor<'a>> {
    let sun = &scene.set.sun;
    match &scene.humans {
        None => scene.looks.iter().zip(&scene.poses[frame]).map(|(l, p)| Actor::new(l, p, sun)).collect(),
        Some(cast) => scene
            .looks
            .par_iter()
            .zip(&scene.poses[frame])
            .zip(&cast.bodies)
            .map(|((l, p), body)| {
                // One cycle per stride walked: the stance foot stays where it landed.
                // Someone standing keeps one phase of the cycle (feet under the hips).
                let stride = body.gait.stride();
                let phase = if stride > 0.0 { crate::scene::travelled(p) / 100.0 / stride } else { 0.3 };
                let mesh = MeshActor::new(&cast.lib, body.clone(), p.x, p.y, p.heading, phase, sun);
                Actor::with_mesh(l, p, sun, Arc::new(mesh))
            })
            .collect(),
    }
}

/// Renders one view of one frame. `frame_id` seeds the sensor noise;
/// `buffers` asks for the per-pixel person ids and depths.
pub fn render_view(
    set: &Set,
    actors: &[Actor],
    cam: &Camera,
    photo: &Photometry,
    frame_id: u32,
    buffers: bool,
) -> ViewRender {
    let (w, h) = (cam.size.width as usize, cam.size.height as usize);
    let k_inv = cam.k.try_inverse().expect("K is invertible");
    let m = cam.r.transpose() * k_inv;
    let meshes: Vec<Option<&MeshActor>> = actors.iter().map(|a| a.mesh.as_deref()).collect();
    const BAND: usize = 8;
    let view_meshes = meshes.iter().any(|m| m.is_some()).then(|| ViewMeshes::new(&meshes, cam, BAND));
    let setup = ViewSetup {
        set,
        actors,
        // Meshes are rasterised, not ray-cast: no culling rectangle for the ray caster.
        person_rects: actors.iter().map(|a| if a.mesh.is_some() { None } else { rect_of(cam, &a.bound_points()) }).collect(),
        block_rects: set
            .blocks
            .iter()
            .map(|b| {
                let mut pts = Vec::with_capacity(8);
                for i in 0..8 {
                    pts.push(WorldPoint::new(
                        if i & 1 == 0 { b.min[0] } else { b.max[0] },
                        if i & 2 == 0 { b.min[1] } else { b.max[1] },
                        if i & 4 == 0 { b.min[2] } else { b.max[2] },
                    ));
                }
                rect_of(cam, &pts)
            })
            .collect(),
        shadow_rects: actors
            .iter()
            .map(|a| {
                let b = &a.shadow_box;
                let pts = [(b.x0, b.y0), (b.x1, b.y0), (b.x0, b.y1), (b.x1, b.y1)].map(|(x, y)| WorldPoint::new(x, y, 0.0));
                rect_of(cam, &pts)
            })
            .collect(),
        o: cam.centre().coords,
        m0: m.column(0).into_owned(),
        m1: m.column(1).into_owned(),
        m2: m.column(2).into_owned(),
        focal: 0.5 * (cam.k[(0, 0)] + cam.k[(1, 1)]),
        sun: Vector3::new(set.sun[0], set.sun[1], set.sun[2]),
        meshes,
        view_meshes,
    };
    let n = actors.len();
    let mut rgb = vec![0u8; w * h * 3];
    let mut ids = if buffers { vec![-1i32; w * h] } else { Vec::new() };
    let mut depth = if buffers { vec![f32::INFINITY; w * h] } else { Vec::new() };
    let counts: Vec<u32> = {
        let rgb_chunks = rgb.par_chunks_mut(w * 3 * BAND);
        type Band<'b> = (usize, (&'b mut [u8], Option<&'b mut [i32]>, Option<&'b mut [f32]>));
        let work = |(band, (rgb_band, mut id_band, mut depth_band)): Band| {
            let mut counts = vec![0u32; 2 * n];
            let rows = rgb_band.len() / (w * 3);
            let samples = setup.view_meshes.as_ref().map(|vm| vm.rasterise(&setup.meshes, band, w));
            if let Some(s) = &samples {
                for &(i, c) in &s.unoccluded {
                    counts[n + i] += c;
                }
            }
            for r in 0..rows {
                let y = band * BAND + r;
                let id_row = id_band.as_deref_mut().map(|s| &mut s[r * w..(r + 1) * w]);
                let depth_row = depth_band.as_deref_mut().map(|s| &mut s[r * w..(r + 1) * w]);
                let mesh_row = samples.as_ref().map(|s| (s, r));
                render_row(&setup, photo, frame_id, cam, y, &mut rgb_band[r * w * 3..(r + 1) * w * 3], id_row, depth_row, &mut counts, mesh_row);
            }
            counts
        };
        let sum = |mut a: Vec<u32>, b: Vec<u32>| {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
            a
        };
        if buffers {
            rgb_chunks
                .zip(ids.par_chunks_mut(w * BAND))
                .zip(depth.par_chunks_mut(w * BAND))
                .enumerate()
                .map(|(i, ((a, b), c))| work((i, (a, Some(b), Some(c)))))
                .reduce(|| vec![0u32; 2 * n], sum)
        } else {
            rgb_chunks.enumerate().map(|(i, a)| work((i, (a, None, None)))).reduce(|| vec![0u32; 2 * n], sum)
        }
    };
    ViewRender {
        rgb: RgbImage::from_raw(w as u32, h as u32, rgb).expect("buffer size"),
        person_ids: buffers.then_some(ids),
        depth: buffers.then_some(depth),
        visible_pixels: counts[..n].to_vec(),
        unoccluded_pixels: counts[n..].to_vec(),
    }
}

#[allow(clippy::too_many_arguments)]
fn render_row(
    s: &ViewSetup,
    photo: &Photometry,
    frame_id: u32,
    cam: &Camera,
    y: usize,
    out: &mut [u8],
    mut ids: Option<&mut [i32]>,
    mut depth: Option<&mut [f32]>,
    counts: &mut [u32],
    mesh_row: Option<(&BandSamples, usize)>,
) {
    let n = s.actors.len();
    let (w, h) = (cam.size.width as usize, cam.size.height as usize);
    let yi = y as i32;
    let people: Vec<(usize, i32, i32)> = s
        .person_rects
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.filter(|r| r.spans_row(yi)).map(|r| (i, r.x0, r.x1)))
        .collect();
    let blocks: Vec<(usize, i32, i32)> = s
        .block_rects
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.filter(|r| r.spans_row(yi)).map(|r| (i, r.x0, r.x1)))
        .collect();
    let shadows: Vec<(usize, i32, i32)> = s
        .shadow_rects
        .iter()
        .enumerate()
        .filter_map(|(i, r)| r.filter(|r| r.spans_row(yi)).map(|r| (i, r.x0, r.x1)))
        .collect();
    let row_d = s.m1 * y as f64 + s.m2;
    let o = s.o;
    let set = s.set;
    let (cxp, cyp) = (w as f32 * 0.5, h as f32 * 0.5);
    let inv_r2 = 1.0 / (cxp * cxp + cyp * cyp);
    let fseed = photo.noise_seed ^ frame_id.wrapping_mul(0x2545_f491);
    for x in 0..w {
        let d = row_d + s.m0 * x as f64;
        let axy = d.x * d.x + d.y * d.y;
        let xi = x as i32;
        let mut best_t = f64::INFINITY;
        let mut hit = Hit::Sky;
        for &(i, x0, x1) in &people {
            if xi < x0 || xi > x1 {
                continue;
            }
            if let Some((t, part, nrm)) = s.actors[i].intersect(&o, &d, axy) {
                counts[n + i] += 1;
                if t < best_t {
                    best_t = t;
                    hit = Hit::Person(i, part, nrm);
                }
            }
        }
        for &(i, x0, x1) in &blocks {
            if xi < x0 || xi > x1 {
                continue;
            }
            let b = &set.blocks[i];
            let (mut t0, mut t1) = (1e-3f64, best_t);
            let mut axis = 0usize;
            let mut ok = true;
            for a in 0..3 {
                let inv = 1.0 / d[a];
                let (mut ta, mut tb) = ((b.min[a] - o[a]) * inv, (b.max[a] - o[a]) * inv);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                if ta > t0 {
                    t0 = ta;
                    axis = a;
                }
                t1 = t1.min(tb);
                if t0 > t1 {
                    ok = false;
                    break;
                }
            }
            if ok && t0 < best_t {
                best_t = t0;
                let mut nrm = Vector3::zeros();
                nrm[axis] = -d[axis].signum();
                hit = Hit::Block(i, nrm);
            }
        }
        if d.z < 0.0 {
            let t = -o.z / d.z;
            if t < best_t {
                best_t = t;
                hit = Hit::Ground;
            }
        }
        let ground_outside = matches!(hit, Hit::Ground) && {
            let (gx, gy) = (o.x + d.x * best_t, o.y + d.y * best_t);
            gx <= set.x0 || gx >= set.x1 || gy <= set.y0 || gy >= set.y1
        };
        // The enclosure is convex and holds the camera: a ray whose ground
        // point is inside it meets no facade first.
        if best_t.is_infinite() || ground_outside {
            // The enclosure: where the ray leaves the rectangle.
            let tx = if d.x > 0.0 { (set.x1 - o.x) / d.x } else if d.x < 0.0 { (set.x0 - o.x) / d.x } else { f64::INFINITY };
            let ty = if d.y > 0.0 { (set.y1 - o.y) / d.y } else if d.y < 0.0 { (set.y0 - o.y) / d.y } else { f64::INFINITY };
            let (t, wall) = if tx < ty { (tx, if d.x > 0.0 { 1 } else { 0 }) } else { (ty, if d.y > 0.0 { 3 } else { 2 }) };
            if t < best_t {
                let p = o + d * t;
                let sc = if wall < 2 { p.y } else { p.x };
                let segs = &set.walls[wall];
                if let Some(k) = segs.iter().position(|f| sc >= f.s0 && sc < f.s1) {
                    if p.z >= 0.0 && p.z <= segs[k].height {
                        best_t = t;
                        hit = Hit::Wall(wall, k);
                    }
                }
            }
        }
        // Shade.
        let p = o + d * best_t;
        let (albedo, nrm, shadowed) = match &hit {
            Hit::Sky => (sky(&d), None, false),
            Hit::Ground => {
                let dn = d.norm();
                let fp = (best_t * dn / s.focal / (-d.z / dn).max(0.05)) as f32;
                let sh = shadows.iter().any(|&(i, x0, x1)| xi >= x0 && xi <= x1 && s.actors[i].shadows(p.x, p.y));
                (ground_albedo(p.x, p.y, fp), Some(Vector3::z()), sh)
            }
            Hit::Wall(wall, k) => {
                let f = &set.walls[*wall][*k];
                let sc = if *wall < 2 { p.y } else { p.x };
                let nrm = match wall {
                    0 => Vector3::x(),
                    1 => -Vector3::x(),
                    2 => Vector3::y(),
                    _ => -Vector3::y(),
                };
                (facade_albedo(f, sc, p.z, *wall), Some(nrm), false)
            }
            Hit::Block(i, nrm) => {
                let b = &set.blocks[*i];
                let base = if nrm.z > 0.5 { b.top } else { b.colour };
                let g = noise3(p.x as f32 * 0.2, p.y as f32 * 0.2, p.z as f32 * 0.2, 51 + *i as u32);
                (scale(base, 0.8 + 0.4 * g), Some(*nrm), false)
            }
            Hit::Person(i, part, nrm) => (s.actors[*i].albedo(*part, &p, nrm), Some(*nrm), false),
        };
        let light = match nrm {
            None => 1.0,
            Some(nv) => {
                let lam = nv.dot(&s.sun).max(0.0) as f32;
                0.42 + if shadowed { 0.0 } else { 0.72 * lam }
            }
        };
        let (dxp, dyp) = (x as f32 - cxp, y as f32 - cyp);
        let vig = 1.0 - photo.vignetting * (dxp * dxp + dyp * dyp) * inv_r2;
        // The meshes' samples in front of the set on this pixel's ray, blended with it.
        let mut mesh_hit: Option<(usize, f32)> = None;
        let blended = mesh_row.and_then(|(bs, r)| {
            let shaded = shade_mesh_samples(s, bs, r, x, y, best_t, &d)?;
            let mut col = [0.0f32; 3];
            let mut per_person: [(usize, u32, f32); SS * SS] = [(usize::MAX, 0, f32::INFINITY); SS * SS];
            for (k, sample) in shaded.iter().enumerate() {
                match sample {
                    Some((actor, c, z)) => {
                        for ch in 0..3 {
                            col[ch] += c[ch];
                        }
                        let slot = per_person.iter().position(|p| p.0 == *actor || p.0 == usize::MAX).unwrap_or(k);
                        per_person[slot] = (*actor, per_person[slot].1 + 1, per_person[slot].2.min(*z));
                    }
                    None => {
                        for ch in 0..3 {
                            col[ch] += albedo[ch] * light;
                        }
                    }
                }
            }
            // The pixel belongs to the person most of its samples show, when at least half do.
            let best = per_person.iter().filter(|p| p.0 != usize::MAX).max_by_key(|p| p.1).copied();
            if let Some((actor, count, z)) = best {
                if count as usize * 2 >= SS * SS {
                    mesh_hit = Some((actor, z));
                }
            }
            Some(col.map(|c| c / (SS * SS) as f32))
        });
        let k = light * photo.gain * vig * 255.0;
        // Sensor noise: four triangular variates (luminance + 3 channels)
        // from two hashes of the pixel, frame and camera.
        let h1 = hash3(x as i32, y as i32, 0, fseed);
        let h2 = hash3(x as i32, y as i32, 1, fseed);
        let byte = |h: u32, k: u32| ((h >> (8 * k)) & 0xff) as f32 * (1.0 / 255.0);
        let tri = |a: f32, b: f32| (a + b - 1.0) * 2.45 * photo.noise_sigma;
        let lum_noise = 0.6 * tri(byte(h1, 0), byte(h1, 1));
        let nz = [tri(byte(h1, 2), byte(h1, 3)) * 0.7, tri(byte(h2, 0), byte(h2, 1)) * 0.7, tri(byte(h2, 2), byte(h2, 3)) * 0.7];
        for ch in 0..3 {
            let v = match blended {
                // Already lit: the same photometry after the blend.
                Some(c) => c[ch] * photo.white_balance[ch] * (photo.gain * vig * 255.0),
                None => albedo[ch] * photo.white_balance[ch] * k,
            } + nz[ch]
                + lum_noise;
            out[x * 3 + ch] = (v.clamp(0.0, 255.0) + 0.5) as u8;
        }
        let person = match (mesh_hit, &hit) {
            (Some((i, _)), _) => Some(i),
            (None, Hit::Person(i, _, _)) => Some(*i),
            _ => None,
        };
        if let Some(i) = person {
            counts[i] += 1;
            if let Some(ids) = ids.as_deref_mut() {
                ids[x] = i as i32;
            }
        }
        if let Some(dep) = depth.as_deref_mut() {
            dep[x] = match mesh_hit {
                Some((_, z)) => z,
                None if best_t.is_finite() => best_t as f32,
                None => f32::INFINITY,
            };
        }
    }
}

/// Shades the mesh samples of pixel `(x, y)` (row `r` of the band) that lie
/// in front of the set (`best_t` along the pixel's ray `d`): per sample,
/// `(actor, lit colour, depth)` or `None` where the set shows. `None` when
/// no sample shows a person. Each triangle is shaded once, at the mean of
/// its samples.
/// One pixel's samples of people: `(actor, lit colour, depth)` where a person shows.
type PixelSamples = [Option<(usize, [f32; 3], f32)>; SS * SS];

fn shade_mesh_samples(s: &ViewSetup, bs: &BandSamples, r: usize, x: usize, y: usize, best_t: f64, d: &Vector3<f64>) -> Option<PixelSamples> {
    let vm = s.view_meshes.as_ref()?;
    let sw = SS * bs.width;
    let mut ids = [NO_SAMPLE; SS * SS];
    let mut zs = [f32::INFINITY; SS * SS];
    let mut any = false;
    for sj in 0..SS {
        for si in 0..SS {
            let k = (r * SS + sj) * sw + x * SS + si;
            let (id, z) = (bs.id[k], bs.depth[k]);
            if id != NO_SAMPLE && (z as f64) < best_t {
                ids[sj * SS + si] = id;
                zs[sj * SS + si] = z;
                any = true;
            }
        }
    }
    if !any {
        return None;
    }
    let mut out = [None; SS * SS];
    for k in 0..SS * SS {
        if ids[k] == NO_SAMPLE || out[k].is_some() {
            continue;
        }
        let id = ids[k];
        // Every sample of this triangle: shade once at their mean position.
        let same = |q: &usize| *q >= k && ids[*q] == id;
        let (mut px, mut py, mut count) = (0.0, 0.0, 0usize);
        for q in (0..SS * SS).filter(same) {
            px += x as f64 + SAMPLE_OFFSETS[q % SS];
            py += y as f64 + SAMPLE_OFFSETS[q / SS];
            count += 1;
        }
        let (px, py) = (px / count as f64, py / count as f64);
        let (actor, ti) = ((id >> 23) as usize, (id & 0x7f_ffff) as usize);
        let m = s.meshes[actor].expect("a mesh actor");
        let (tri, material) = m.body.triangles[ti];
        let w = vm.weights(&s.meshes, actor, ti, px, py);
        let mut rest = Vector3::zeros();
        let mut n = Vector3::<f32>::zeros();
        let mut hem = 0.0f32;
        for c in 0..3 {
            let v = tri[c] as usize;
            rest += m.body.rest[v] * w[c];
            n += m.normals[v] * w[c] as f32;
            hem += m.body.hem.get(v).copied().unwrap_or(0.0) * w[c] as f32;
        }
        let mut n = n.try_normalize(1e-9).unwrap_or_else(Vector3::z).cast::<f64>();
        // Two-sided: open helper surfaces (hair, skirt) face the viewer either way.
        if n.dot(d) > 0.0 {
            n = -n;
        }
        let albedo = m.body.albedo(material, &rest);
        // Seams: a garment's edge is darker.
        let albedo = if material == crate::human::cast::Material::Skin { albedo } else { albedo.map(|a| a * (1.0 - 0.45 * hem.clamp(0.0, 1.0))) };
        let light = 0.42 + 0.72 * n.dot(&s.sun).max(0.0) as f32;
        let c = albedo.map(|a| a * light);
        for q in (0..SS * SS).filter(same) {
            out[q] = Some((actor, c, zs[q]));
        }
    }
    Some(out)
}
