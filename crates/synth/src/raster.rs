//! The people as triangle meshes: a z-buffered rasteriser with four
//! samples per pixel (2x2, anti-aliased edges), run band by band beside the
//! ray caster of the set ([`crate::render`]), and the people's cast shadows
//! on the ground as a height-field of their triangles projected along the
//! sun.
//!
//! Why rasterise and not cast rays at the triangles: a body is about 27,000
//! triangles of a few pixels each, seen by seven cameras; scan-converting
//! each triangle once per view touches only the samples it covers, where a
//! ray caster would need a BVH per body and per frame (the bodies move) and
//! a traversal per sample. The set stays ray-cast, and each sample of a
//! person is kept where it is nearer than the set's surface on the pixel's
//! ray, so furniture in front of a person still hides it.

use std::sync::Arc;

use mvassoc_geometry::{Camera, WorldPoint};
use nalgebra::{Matrix3, Vector3};

use crate::human::cast::{Body, Library, Material};

/// Samples per pixel side.
pub const SS: usize = 2;
/// Sample offsets within a pixel (pixel centres are at integer coordinates, as the rays').
pub const SAMPLE_OFFSETS: [f64; SS] = [-0.25, 0.25];

/// A person drawn as a mesh at one frame.
#[derive(Clone, Debug)]
pub struct MeshActor {
    pub body: Arc<Body>,
    /// Posed vertices in world coordinates (cm).
    pub world: Vec<Vector3<f64>>,
    /// Vertex normals (world, unit).
    pub normals: Vec<Vector3<f32>>,
    /// The foot point: between the ankles, on the ground.
    pub foot: WorldPoint,
    pub shadow: ShadowMap,
}

impl MeshActor {
    /// Poses `body` at `phase` of its cycle, standing at `(x, y)` facing `heading` (radians, 0 = +X).
    pub fn new(lib: &Library, body: Arc<Body>, x: f64, y: f64, heading: f64, phase: f64, sun: &[f64; 3]) -> Self {
        let (fwd, lat) = ((heading.cos(), heading.sin()), (-heading.sin(), heading.cos()));
        // Body frame (m): +X left, -Y forward, Z up; world (cm).
        let to_world = |p: &Vector3<f64>| Vector3::new(x + 100.0 * (lat.0 * p.x - fwd.0 * p.y), y + 100.0 * (lat.1 * p.x - fwd.1 * p.y), 100.0 * p.z);
        let (posed, foot) = body.posed(lib, phase);
        let world: Vec<Vector3<f64>> = posed.iter().map(to_world).collect();
        let mut normals = vec![Vector3::<f64>::zeros(); world.len()];
        for (t, _) in &body.triangles {
            let [a, b, c] = t.map(|v| world[v as usize]);
            // Area-weighted face normal (the mesh's faces wind counter-clockwise seen from outside).
            let n = (b - a).cross(&(c - a));
            for &v in t {
                normals[v as usize] += n;
            }
        }
        let normals = normals.iter().map(|n| n.try_normalize(1e-12).unwrap_or_else(Vector3::z).cast::<f32>()).collect();
        let f = to_world(&foot);
        let shadow = ShadowMap::new(&world, &body.triangles, sun);
        Self { body, world, normals, foot: WorldPoint::new(f.x, f.y, 0.0), shadow }
    }

    /// The vertices that are drawn (for boxes and culling).
    pub fn drawn_vertices(&self) -> impl Iterator<Item = &Vector3<f64>> {
        self.body.triangles.iter().flat_map(|(t, _)| t.iter()).map(|&v| &self.world[v as usize])
    }
}

/// A person's shadow on the ground: which 2 cm cells the body hides from the sun.
#[derive(Clone, Debug)]
pub struct ShadowMap {
    x0: f64,
    y0: f64,
    w: usize,
    h: usize,
    cells: Vec<bool>,
}

const SHADOW_CELL: f64 = 2.0;

impl ShadowMap {
    fn new(world: &[Vector3<f64>], triangles: &[([u32; 3], Material)], sun: &[f64; 3]) -> Self {
        let sz = sun[2].max(0.2);
        let onto_ground = |p: &Vector3<f64>| (p.x - sun[0] / sz * p.z, p.y - sun[1] / sz * p.z);
        let pts: Vec<(f64, f64)> = world.iter().map(onto_ground).collect();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for (t, _) in triangles {
            for &v in t {
                let (x, y) = pts[v as usize];
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
        if x0 > x1 {
            return Self { x0: 0.0, y0: 0.0, w: 0, h: 0, cells: Vec::new() };
        }
        let (w, h) = (((x1 - x0) / SHADOW_CELL) as usize + 2, ((y1 - y0) / SHADOW_CELL) as usize + 2);
        let mut cells = vec![false; w * h];
        for (t, _) in triangles {
            let p = t.map(|v| {
                let (x, y) = pts[v as usize];
                [(x - x0) / SHADOW_CELL, (y - y0) / SHADOW_CELL]
            });
            scan(p, w, h, 0.5, |cx, cy| cells[cy * w + cx] = true);
        }
        Self { x0, y0, w, h, cells }
    }

    /// The ground area the shadow can touch: `(x0, y0, x1, y1)` (cm).
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        (self.x0, self.y0, self.x0 + self.w as f64 * SHADOW_CELL, self.y0 + self.h as f64 * SHADOW_CELL)
    }

    /// Whether the ground point lies in the shadow.
    #[inline]
    pub fn covers(&self, x: f64, y: f64) -> bool {
        let (cx, cy) = ((x - self.x0) / SHADOW_CELL, (y - self.y0) / SHADOW_CELL);
        if cx < 0.0 || cy < 0.0 {
            return false;
        }
        let (cx, cy) = (cx as usize, cy as usize);
        cx < self.w && cy < self.h && self.cells[cy * self.w + cx]
    }
}

/// Calls `f` for every grid point `(i + offset, j + offset)` inside the
/// triangle `p` (grid `w` x `h`), edges by the top-left rule so that
/// triangles sharing an edge never both cover a point.
fn scan(p: [[f64; 2]; 3], w: usize, h: usize, offset: f64, mut f: impl FnMut(usize, usize)) {
    let area = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
    if area == 0.0 || !area.is_finite() {
        return;
    }
    // Counter-clockwise in the grid's axes.
    let p = if area < 0.0 { [p[0], p[2], p[1]] } else { p };
    let (xmin, xmax) = (p[0][0].min(p[1][0]).min(p[2][0]), p[0][0].max(p[1][0]).max(p[2][0]));
    let (ymin, ymax) = (p[0][1].min(p[1][1]).min(p[2][1]), p[0][1].max(p[1][1]).max(p[2][1]));
    let i0 = ((xmin - offset).ceil().max(0.0)) as usize;
    let j0 = ((ymin - offset).ceil().max(0.0)) as usize;
    let i1 = (xmax - offset).floor().min(w as f64 - 1.0);
    let j1 = (ymax - offset).floor().min(h as f64 - 1.0);
    if i1 < 0.0 || j1 < 0.0 {
        return;
    }
    let (i1, j1) = (i1 as usize, j1 as usize);
    let edge = |a: [f64; 2], b: [f64; 2], x: f64, y: f64| (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
    // Top-left rule: a point on an edge counts only for a top or left edge.
    let owns = |a: [f64; 2], b: [f64; 2]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        dy < 0.0 || (dy == 0.0 && dx > 0.0)
    };
    let o = [owns(p[0], p[1]), owns(p[1], p[2]), owns(p[2], p[0])];
    for j in j0..=j1 {
        let y = j as f64 + offset;
        for i in i0..=i1 {
            let x = i as f64 + offset;
            let e = [edge(p[0], p[1], x, y), edge(p[1], p[2], x, y), edge(p[2], p[0], x, y)];
            if (0..3).all(|k| e[k] > 0.0 || (e[k] == 0.0 && o[k])) {
                f(i, j);
            }
        }
    }
}

/// Screen-space barycentric weights of `(x, y)` in triangle `p` (sub-areas over the area).
fn barycentric(p: [[f64; 2]; 3], x: f64, y: f64) -> [f64; 3] {
    let area = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
    let w0 = ((p[1][0] - x) * (p[2][1] - y) - (p[1][1] - y) * (p[2][0] - x)) / area;
    let w1 = ((p[2][0] - x) * (p[0][1] - y) - (p[2][1] - y) * (p[0][0] - x)) / area;
    [w0, w1, 1.0 - w0 - w1]
}

/// The people's triangles projected into one view.
pub struct ViewMeshes {
    /// Per mesh actor (by actor index): projected vertices `(x, y, z)` (pixels, camera depth in cm).
    pub projected: Vec<Option<Vec<[f64; 3]>>>,
    /// Per band of rows, the triangles crossing it: `(actor, triangle index)`.
    pub bands: Vec<Vec<(u32, u32)>>,
    pub band_rows: usize,
}

/// A band's samples: the nearest person surface per sample, and per person
/// how many pixels of the band its own triangles cover (≥ 2 of 4 samples),
/// nothing in front considered.
pub struct BandSamples {
    pub width: usize,
    /// Per sample (row-major, `SS * width` per sample row): depth (cm) and `(actor << 23) | triangle`.
    pub depth: Vec<f32>,
    pub id: Vec<u32>,
    pub unoccluded: Vec<(usize, u32)>,
}

pub const NO_SAMPLE: u32 = u32::MAX;

impl ViewMeshes {
    /// Projects the mesh actors (`meshes[i]` for actor `i`) into `cam`, and bins their triangles by bands of `band_rows`.
    pub fn new(meshes: &[Option<&MeshActor>], cam: &Camera, band_rows: usize) -> Self {
        let (w, h) = (cam.size.width as f64, cam.size.height as f64);
        let nb = (cam.size.height as usize).div_ceil(band_rows);
        let mut bands = vec![Vec::new(); nb];
        let k: Matrix3<f64> = cam.k;
        let projected = meshes
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let m = (*m)?;
                let proj: Vec<[f64; 3]> = m
                    .world
                    .iter()
                    .map(|p| {
                        let c = cam.r * p + cam.t;
                        let q = k * c;
                        [q.x / q.z, q.y / q.z, c.z]
                    })
                    .collect();
                for (ti, (t, _)) in m.body.triangles.iter().enumerate() {
                    let p = t.map(|v| proj[v as usize]);
                    // A triangle reaching behind the camera, or off the image, is not drawn.
                    if p.iter().any(|q| q[2] < 10.0) {
                        continue;
                    }
                    let (ymin, ymax) = (p[0][1].min(p[1][1]).min(p[2][1]), p[0][1].max(p[1][1]).max(p[2][1]));
                    let (xmin, xmax) = (p[0][0].min(p[1][0]).min(p[2][0]), p[0][0].max(p[1][0]).max(p[2][0]));
                    if ymax < -1.0 || ymin > h || xmax < -1.0 || xmin > w {
                        continue;
                    }
                    // A closed surface's face turned away from the camera is hidden by its front:
                    // in pixel axes (x right, y down) a face towards the camera winds clockwise.
                    if ti < m.body.closed && (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]) > 0.0 {
                        continue;
                    }
                    let b0 = ((ymin - 0.5).max(0.0) as usize / band_rows).min(nb - 1);
                    let b1 = ((ymax + 0.5).max(0.0) as usize / band_rows).min(nb - 1);
                    for band in &mut bands[b0..=b1] {
                        band.push((i as u32, ti as u32));
                    }
                }
                Some(proj)
            })
            .collect();
        Self { projected, bands, band_rows }
    }

    /// Rasterises band `b` (rows `b * band_rows ..`) of a `width`-pixel view.
    pub fn rasterise(&self, meshes: &[Option<&MeshActor>], b: usize, width: usize) -> BandSamples {
        let sw = SS * width;
        let rows = self.band_rows * SS;
        let mut depth = vec![f32::INFINITY; sw * rows];
        let mut id = vec![NO_SAMPLE; sw * rows];
        let mut cover = vec![0u8; width * self.band_rows];
        let mut unoccluded = Vec::new();
        let y_base = (b * self.band_rows) as f64;
        let list = &self.bands[b];
        let mut k = 0;
        while k < list.len() {
            let actor = list[k].0;
            let (mut cx0, mut cx1) = (usize::MAX, 0usize);
            while k < list.len() && list[k].0 == actor {
                let (a, ti) = list[k];
                k += 1;
                let m = meshes[a as usize].expect("a mesh actor");
                let proj = self.projected[a as usize].as_ref().expect("projected");
                let t = m.body.triangles[ti as usize].0;
                let p = t.map(|v| proj[v as usize]);
                // Sample grid coordinates: sample (i, j) is at pixel x = (i + 0.5) / SS - 0.5.
                let g = p.map(|q| [(q[0] + 0.5) * SS as f64 - 0.5, (q[1] - y_base + 0.5) * SS as f64 - 0.5]);
                let inv_z = p.map(|q| 1.0 / q[2]);
                let id_here = (a << 23) | ti;
                scan(g, sw, rows, 0.0, |i, j| {
                    // Depth perspective-correct: 1/z is linear in the image.
                    let w = barycentric(g, i as f64, j as f64);
                    let z = (1.0 / (w[0] * inv_z[0] + w[1] * inv_z[1] + w[2] * inv_z[2])) as f32;
                    let s = j * sw + i;
                    if z < depth[s] {
                        depth[s] = z;
                        id[s] = id_here;
                    }
                    let px = i / SS;
                    cover[(j / SS) * width + px] |= 1 << ((j % SS) * SS + i % SS);
                    cx0 = cx0.min(px);
                    cx1 = cx1.max(px);
                });
            }
            if cx0 <= cx1 {
                let mut n = 0u32;
                for r in 0..self.band_rows {
                    for c in &mut cover[r * width + cx0..=r * width + cx1] {
                        n += (c.count_ones() >= 2) as u32;
                        *c = 0;
                    }
                }
                unoccluded.push((actor as usize, n));
            }
        }
        BandSamples { width, depth, id, unoccluded }
    }

    /// Perspective-correct barycentric weights of pixel point `(x, y)` in
    /// triangle `ti` of actor `a`.
    pub fn weights(&self, meshes: &[Option<&MeshActor>], a: usize, ti: usize, x: f64, y: f64) -> [f64; 3] {
        let m = meshes[a].expect("a mesh actor");
        let proj = self.projected[a].as_ref().expect("projected");
        let p = m.body.triangles[ti].0.map(|v| proj[v as usize]);
        let w = barycentric(p.map(|q| [q[0], q[1]]), x, y);
        let q = [w[0] / p[0][2], w[1] / p[1][2], w[2] / p[2][2]];
        let s = q[0] + q[1] + q[2];
        [q[0] / s, q[1] / s, q[2] / s]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangles_sharing_an_edge_cover_each_grid_point_once() {
        // A square of two triangles over a 10x10 grid: every point inside counted exactly once.
        let mut count = [0u8; 100];
        let (a, b, c, d) = ([1.0, 1.0], [8.0, 1.0], [8.0, 8.0], [1.0, 8.0]);
        for t in [[a, b, c], [a, c, d]] {
            scan(t, 10, 10, 0.0, |i, j| count[j * 10 + i] += 1);
        }
        assert!(count.iter().all(|&n| n <= 1), "no point twice");
        // Points strictly inside and on the top/left edges: x in 1..8, y in 1..8 → 7 x 7.
        assert_eq!(count.iter().filter(|&&n| n == 1).count(), 49);
        // Winding does not matter.
        let mut n = 0;
        scan([a, c, b], 10, 10, 0.0, |_, _| n += 1);
        assert_eq!(n, 28, "half the square (the diagonal's points to one triangle)");
    }
}
