//! The people of a scene as MakeHuman bodies: the shared assets
//! ([`Library`]), each person's sampled body, gait and outfit
//! ([`HumanLook`]), and what the renderer needs of them ([`Body`]: the
//! skinned triangles to draw, each vertex's material and its place on the
//! body at rest, where fabric patterns are drawn so that they move with the
//! body and look the same from every view).

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::assets;
use super::fcurve::Animation;
use super::gait::Gait;
use super::macros::Macros;
use super::obj::Mesh;
use super::rig::{to_armature, RigSpec, Skeleton};
use super::skin::Weights;
use crate::scene::jitter;

/// The walk cycle file below the assets folder.
pub const WALK_CYCLE: &str = "mpfb2/walkcycles/crappy_experimental_female.json";

/// Everything the people share: mesh, rig, weights, walk cycle.
#[derive(Clone, Debug)]
pub struct Library {
    pub dir: PathBuf,
    pub mesh: Mesh,
    pub rig: RigSpec,
    /// Skinning weights by bone index (every placed skeleton has the rig's bone order).
    pub weights: Weights,
    pub cycle: Animation,
    /// Quads and triangles of each drawn group, split into triangles (vertex indices).
    pub skin_triangles: Vec<[u32; 3]>,
    pub hair_triangles: Vec<[u32; 3]>,
    pub skirt_triangles: Vec<[u32; 3]>,
    pub tights_triangles: Vec<[u32; 3]>,
    pub eye_triangles: Vec<[u32; 3]>,
}

fn triangles(mesh: &Mesh, group: &str) -> Vec<[u32; 3]> {
    let mut out = Vec::new();
    for f in mesh.faces.iter().filter(|f| mesh.groups[f.group] == group) {
        let v = &f.vertices;
        for k in 1..v.len() - 1 {
            out.push([v[0], v[k], v[k + 1]]);
        }
    }
    out
}

impl Library {
    /// Loads the assets from the model cache `models`, fetching them first
    /// when absent. Errors are one line naming the file.
    pub fn load(models: Option<&Path>) -> Result<Self, String> {
        let dir = assets::ensure(models)?;
        let mesh = Mesh::read(&assets::base_mesh(&dir))?;
        let rig = RigSpec::read(&dir.join("mpfb2/rigs/standard/rig.default.json"))?;
        let skeleton = rig.place(&mesh, &mesh.positions)?;
        let weights = Weights::read(&dir.join("mpfb2/rigs/standard/weights.default.json"), &skeleton, mesh.positions.len())?;
        let cycle = Animation::read(&dir.join(WALK_CYCLE))?;
        let skin_triangles = triangles(&mesh, "body");
        if skin_triangles.is_empty() {
            return Err(format!("{}: no faces in the group body", assets::base_mesh(&dir).display()));
        }
        let mut eye_triangles = triangles(&mesh, "helper-l-eye");
        eye_triangles.extend(triangles(&mesh, "helper-r-eye"));
        Ok(Self {
            hair_triangles: triangles(&mesh, "helper-hair"),
            skirt_triangles: triangles(&mesh, "helper-skirt"),
            tights_triangles: triangles(&mesh, "helper-tights"),
            eye_triangles,
            dir,
            mesh,
            rig,
            weights,
            cycle,
            skin_triangles,
        })
    }

    /// The shape targets' folder.
    pub fn targets_dir(&self) -> PathBuf {
        self.dir.join("mpfb2/targets")
    }
}

/// A fabric's pattern, drawn in the body's rest coordinates (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fabric {
    Plain,
    /// Horizontal stripes of the given period.
    Stripes(f64),
    /// Vertical stripes (around the body) of the given period.
    Pinstripes(f64),
    /// Two crossing sets of stripes.
    Plaid(f64),
    /// Round dots on a grid of the given pitch.
    Dots(f64),
    /// A block of the second colour on the chest.
    Logo,
    /// A word in the second colour across the chest (its seed picks the letters).
    Text(u32),
    /// The second colour above the given height fraction of the torso.
    TwoTone(f64),
}

/// What covers the upper body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Top {
    ShortSleeves,
    LongSleeves,
    /// Long sleeves, open at the front over a shirt of the second colour.
    OpenJacket,
}

/// What covers the legs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bottom {
    Trousers,
    Shorts,
    Skirt,
}

/// How the head is covered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Hair {
    Short,
    /// MakeHuman's hair helper: a volume over the head to the neck.
    Long,
    Bald,
}

/// A person's clothes and colours (linear RGB 0..1).
#[derive(Clone, Debug, PartialEq)]
pub struct Outfit {
    pub top: Top,
    pub top_colour: [f32; 3],
    pub top_colour2: [f32; 3],
    pub fabric: Fabric,
    pub bottom: Bottom,
    pub bottom_colour: [f32; 3],
    pub shoes: [f32; 3],
    pub skin: [f32; 3],
    pub hair: Hair,
    pub hair_colour: [f32; 3],
    /// Seed of the fine texture.
    pub tex_seed: u32,
    /// A backpack of this colour, if any.
    pub backpack: Option<[f32; 3]>,
}

/// One person: body sliders, gait and outfit.
#[derive(Clone, Debug, PartialEq)]
pub struct HumanLook {
    pub macros: Macros,
    /// Step length over the cycle's (1 = as keyed); 0 for a person standing.
    pub stride_scale: f64,
    pub outfit: Outfit,
}

/// Top colours (none close to a skin tone, so that a top never reads as bare skin).
const TOPS: [[f32; 3]; 14] = [
    [0.60, 0.08, 0.07],
    [0.06, 0.09, 0.25],
    [0.80, 0.80, 0.78],
    [0.05, 0.05, 0.05],
    [0.35, 0.35, 0.36],
    [0.10, 0.35, 0.12],
    [0.80, 0.65, 0.08],
    [0.35, 0.55, 0.80],
    [0.85, 0.35, 0.05],
    [0.30, 0.10, 0.40],
    [0.35, 0.05, 0.10],
    [0.05, 0.40, 0.40],
    [0.20, 0.30, 0.60],
    [0.55, 0.60, 0.20],
];
const BOTTOMS: [[f32; 3]; 7] = [
    [0.05, 0.07, 0.16],
    [0.04, 0.04, 0.04],
    [0.25, 0.25, 0.26],
    [0.55, 0.47, 0.32],
    [0.22, 0.14, 0.08],
    [0.12, 0.18, 0.35],
    [0.30, 0.32, 0.22],
];
/// Skin albedos from light to dark, and the race mix each suggests.
const SKINS: [([f32; 3], [f64; 3]); 5] = [
    ([0.82, 0.62, 0.50], [0.0, 0.2, 0.8]),
    ([0.72, 0.52, 0.38], [0.1, 0.5, 0.4]),
    ([0.58, 0.40, 0.28], [0.3, 0.4, 0.3]),
    ([0.42, 0.28, 0.18], [0.7, 0.1, 0.2]),
    ([0.26, 0.17, 0.11], [0.9, 0.0, 0.1]),
];
const HAIRS: [[f32; 3]; 5] = [[0.04, 0.03, 0.02], [0.20, 0.12, 0.06], [0.50, 0.38, 0.20], [0.55, 0.55, 0.55], [0.30, 0.08, 0.03]];


impl HumanLook {
    /// A random adult: sex, age 18-75, weight, muscle and height within
    /// MakeHuman's human range, a skin tone with a matching race mix, and
    /// an outfit. `standing` people keep their feet under the hips.
    pub fn random(rng: &mut ChaCha8Rng, standing: bool) -> Self {
        let gender = if rng.random_bool(0.5) { rng.random_range(0.0..0.25) } else { rng.random_range(0.75..1.0) };
        let years = rng.random_range(18.0..75.0);
        let (skin, race) = SKINS[rng.random_range(0..SKINS.len())];
        let macros = Macros {
            gender,
            age: Macros::age_slider(years),
            muscle: rng.random_range(0.3..0.8),
            weight: rng.random_range(0.25..0.85),
            height: rng.random_range(0.2..0.8),
            proportions: rng.random_range(0.5..0.9),
            race,
        };
        let female = gender < 0.5;
        let pick = crate::scene::pick_skewed;
        let i = pick(rng, TOPS.len());
        let top_colour = jitter(rng, TOPS[i], 0.08);
        let top_colour2 = crate::scene::contrasting(rng, &TOPS, top_colour, 0.35, 0.3);
        let fabric = match rng.random_range(0..12) {
            0..=3 => Fabric::Plain,
            4 => Fabric::Stripes(rng.random_range(0.04..0.10)),
            5 => Fabric::Pinstripes(rng.random_range(0.03..0.07)),
            6 => Fabric::Plaid(rng.random_range(0.05..0.10)),
            7 => Fabric::Dots(rng.random_range(0.03..0.06)),
            8 => Fabric::Logo,
            9 => Fabric::Text(rng.random()),
            _ => Fabric::TwoTone(rng.random_range(0.45..0.7)),
        };
        let top = match rng.random_range(0..10) {
            0..=3 => Top::ShortSleeves,
            4..=7 => Top::LongSleeves,
            _ => Top::OpenJacket,
        };
        let bottom = match rng.random_range(0..10) {
            0..=6 => Bottom::Trousers,
            7 => Bottom::Shorts,
            _ if female => Bottom::Skirt,
            _ => Bottom::Trousers,
        };
        let hair = match rng.random_range(0..10) {
            0..=5 => Hair::Short,
            6..=8 if female => Hair::Long,
            6..=8 => Hair::Short,
            _ => Hair::Bald,
        };
        let hair = if years > 60.0 && rng.random_bool(0.4) && !female { Hair::Bald } else { hair };
        let grey = years > 55.0 && rng.random_bool(0.6);
        let i = if grey { 3 } else { rng.random_range(0..HAIRS.len()) };
        let hair_colour = jitter(rng, HAIRS[i], 0.1);
        let i = pick(rng, BOTTOMS.len());
        let bottom_colour = jitter(rng, BOTTOMS[i], 0.1);
        let i = rng.random_range(0..4);
        let shoes = jitter(rng, [[0.04, 0.04, 0.04], [0.7, 0.7, 0.7], [0.3, 0.15, 0.07], [0.15, 0.15, 0.3]][i], 0.1);
        let skin = jitter(rng, skin, 0.04);
        let backpack = if rng.random_bool(0.15) {
            let i = rng.random_range(0..4);
            Some(jitter(rng, [[0.05, 0.05, 0.05], [0.10, 0.15, 0.35], [0.45, 0.10, 0.08], [0.25, 0.30, 0.15]][i], 0.1))
        } else {
            None
        };
        let outfit = Outfit {
            top,
            top_colour,
            top_colour2,
            fabric,
            bottom,
            bottom_colour,
            shoes,
            skin,
            hair,
            hair_colour,
            tex_seed: rng.random(),
            backpack,
        };
        let stride_scale = if standing { 0.0 } else { rng.random_range(1.2..1.45) };
        Self { macros, stride_scale, outfit }
    }
}

/// What a surface point is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Material {
    Skin = 0,
    Hair,
    Top,
    Bottom,
    Shoes,
    Eye,
    Bag,
}

/// One person ready to pose: skeleton, gait, rest positions and materials.
#[derive(Clone, Debug)]
pub struct Body {
    pub look: HumanLook,
    pub skeleton: Skeleton,
    pub gait: Gait,
    /// Rest positions (armature space, m) of every vertex: the mesh's, then
    /// those of carried things (a backpack), each moving rigidly with one bone ([`Body::carried`]).
    pub rest: Vec<Vector3<f64>>,
    /// The bone each vertex after the mesh's moves with.
    pub carried: Vec<u16>,
    /// The triangles to draw, each with its material.
    pub triangles: Vec<([u32; 3], Material)>,
    /// The first `closed` triangles bound closed surfaces (the skin, the
    /// eyes), wound counter-clockwise seen from outside: their back faces
    /// can be skipped. The rest (hair, skirt, trousers) are open, drawn two-sided.
    pub closed: usize,
    /// Per vertex, its material on the skin (the body group).
    pub skin_material: Vec<Material>,
    /// Per vertex, 1 on a garment's edge (a hem, the waistband, a collar, a
    /// shoe's rim: where the skin's material changes), 0 elsewhere; drawn darker.
    pub hem: Vec<f32>,
    /// Height of the ground below the armature's origin (m, negative).
    pub ground: f64,
    /// Torso axis and radius at rest (for patterns around the body).
    pub axis: (f64, f64),
    /// Heights at rest: waist, the top of the shoulders.
    pub waist: f64,
    pub shoulders: f64,
}

impl Body {
    /// Shapes, rigs and dresses one person.
    pub fn build(lib: &Library, look: &HumanLook) -> Result<Self, String> {
        let positions = look.macros.shape(&lib.mesh.positions, &lib.targets_dir())?;
        let skeleton = lib.rig.place(&lib.mesh, &positions)?;
        let gait = Gait::new(&skeleton, &lib.cycle, look.stride_scale)?;
        let mut rest: Vec<Vector3<f64>> = positions.iter().map(|p| to_armature(*p)).collect();
        // Every bone the dressing reads, checked once (the gait checks the limbs' own).
        for n in ["spine02", "spine04", "clavicle.L", "head", "lowerleg01.L", "foot.L", "upperarm01.L", "upperarm01.R", "lowerarm01.L", "lowerarm01.R", "wrist.L", "wrist.R", "upperleg01.L", "upperleg01.R"] {
            skeleton.find(n).ok_or_else(|| format!("{}: the rig has no bone {n}", lib.dir.join("mpfb2/rigs/standard/rig.default.json").display()))?;
        }
        let bone = |n: &str| skeleton.bones[skeleton.find(n).expect("checked above")].clone();
        let waist = bone("spine04").head.z;
        let shoulders = bone("clavicle.L").tail.z;
        let ankle = bone("foot.L").head.z;
        let knee = bone("lowerleg01.L").head.z;
        let head = bone("head");
        let dominant = lib.weights.dominant();
        let name_of = |v: usize| dominant[v].map(|b| skeleton.bones[b as usize].name.as_str()).unwrap_or("");
        // Arm position along shoulder-elbow-wrist, 0 at the shoulder, 1 at the elbow, 2 at the wrist.
        let joints = |side: &str| [bone(&format!("upperarm01.{side}")).head, bone(&format!("lowerarm01.{side}")).head, bone(&format!("wrist.{side}")).head];
        let arms = [joints("L"), joints("R")];
        let along_arm = |p: Vector3<f64>, side: &str| -> f64 {
            let [s, e, w] = arms[usize::from(side == "R")];
            let t1 = (p - s).dot(&(e - s)) / (e - s).norm_squared();
            if t1 < 1.0 {
                t1
            } else {
                1.0 + (p - e).dot(&(w - e)) / (w - e).norm_squared()
            }
        };
        let o = &look.outfit;
        // The head's centre at rest, for the hairline.
        let head_c = (head.head + head.tail) * 0.5;
        let skin_material: Vec<Material> = (0..rest.len())
            .map(|v| {
                let p = rest[v];
                let n = name_of(v);
                let side = if n.ends_with(".L") { "L" } else { "R" };
                let is = |prefixes: &[&str]| prefixes.iter().any(|x| n.starts_with(x));
                if is(&["foot", "toe"]) || (is(&["lowerleg02"]) && p.z < ankle + 0.05) {
                    return Material::Shoes;
                }
                if is(&["head", "jaw", "neck", "oculi", "levator", "oris", "risorius", "temporalis", "special", "tongue", "eye", "orbicularis"]) {
                    let scalp = p.z > head_c.z + 0.02 || (p.y > head_c.y + 0.035 && p.z > head_c.z - 0.06);
                    return if o.hair != Hair::Bald && scalp && is(&["head", "temporalis", "special"]) { Material::Hair } else { Material::Skin };
                }
                if is(&["wrist", "finger", "metacarpal"]) {
                    return Material::Skin;
                }
                if is(&["upperarm", "lowerarm", "shoulder"]) {
                    let t = along_arm(p, side);
                    let sleeve = match o.top {
                        Top::ShortSleeves => 0.45,
                        _ => 1.92,
                    };
                    return if t < sleeve { Material::Top } else { Material::Skin };
                }
                if p.z >= waist {
                    return Material::Top;
                }
                let leg_end = match o.bottom {
                    Bottom::Trousers => ankle + 0.04,
                    Bottom::Shorts => knee + 0.07,
                    // Under the skirt the thighs are bare (tights-coloured skin).
                    Bottom::Skirt => waist - 0.12,
                };
                if p.z > leg_end {
                    Material::Bottom
                } else {
                    Material::Skin
                }
            })
            .collect();
        // Clothes stand off the skin (by their thickness, along the rest normal), and their
        // edges are marked: a step and a darker seam where skin meets cloth or cloth meets cloth.
        let mut normals = vec![Vector3::<f64>::zeros(); rest.len()];
        let mut hem = vec![0.0f32; rest.len()];
        for t in &lib.skin_triangles {
            let [a, b, c] = t.map(|v| rest[v as usize]);
            let n = (b - a).cross(&(c - a));
            for &v in t {
                normals[v as usize] += n;
            }
            let m = t.map(|v| skin_material[v as usize]);
            if m[0] != m[1] || m[1] != m[2] {
                for &v in t {
                    if skin_material[v as usize] != Material::Skin {
                        hem[v as usize] = 1.0;
                    }
                }
            }
        }
        for (v, p) in rest.iter_mut().enumerate() {
            let thickness = match skin_material[v] {
                Material::Top => 0.012,
                Material::Bottom => 0.008,
                Material::Shoes => 0.01,
                _ => 0.0,
            };
            if let Some(n) = normals[v].try_normalize(1e-12) {
                *p += n * thickness;
            }
        }
        let mut triangles: Vec<([u32; 3], Material)> = lib
            .skin_triangles
            .iter()
            .map(|t| {
                // A triangle takes the material most of its corners have (ties: the first corner's).
                let m = t.map(|v| skin_material[v as usize]);
                let mat = if m[1] == m[2] { m[1] } else { m[0] };
                (*t, mat)
            })
            .collect();
        triangles.extend(lib.eye_triangles.iter().map(|t| (*t, Material::Eye)));
        let closed = triangles.len();
        let mut carried = Vec::new();
        if o.backpack.is_some() {
            // A box on the back, from below the shoulder blades to above the waist,
            // its front on the back's surface, moving with the chest.
            let spine = skeleton.find("spine02").expect("checked above");
            let (z0, z1) = (waist + 0.04, shoulders - 0.06);
            let back = (0..lib.mesh.positions.len())
                .filter(|&v| skin_material[v] == Material::Top && rest[v].z > z0 && rest[v].z < z1 && rest[v].x.abs() < 0.08)
                .map(|v| rest[v].y)
                .fold(f64::NEG_INFINITY, f64::max);
            if back.is_finite() {
                let (x, y0, y1) = (0.15, back - 0.02, back + 0.13);
                let base = rest.len() as u32;
                for k in 0..8 {
                    rest.push(Vector3::new(if k & 1 == 0 { -x } else { x }, if k & 2 == 0 { y0 } else { y1 }, if k & 4 == 0 { z0 } else { z1 }));
                    carried.push(spine as u16);
                }
                // The six faces, two triangles each.
                for q in [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]] {
                    let q = q.map(|i| base + i);
                    triangles.push(([q[0], q[1], q[2]], Material::Bag));
                    triangles.push(([q[0], q[2], q[3]], Material::Bag));
                }
            }
        }
        if o.hair == Hair::Long {
            triangles.extend(lib.hair_triangles.iter().map(|t| (*t, Material::Hair)));
        }
        match o.bottom {
            Bottom::Skirt => triangles.extend(lib.skirt_triangles.iter().map(|t| (*t, Material::Bottom))),
            Bottom::Trousers => {
                // The tights helper, a little outside the legs, gives trousers their looser outline;
                // only its part above the shoes.
                triangles.extend(lib.tights_triangles.iter().filter(|t| t.iter().all(|&v| rest[v as usize].z > ankle + 0.05)).map(|t| (*t, Material::Bottom)))
            }
            Bottom::Shorts => {}
        }
        // The ground: the lowest skin point over the cycle.
        let mut ground = f64::INFINITY;
        for k in 0..16 {
            let pose = gait.pose(&skeleton, &lib.cycle, k as f64 / 16.0);
            let moved = lib.weights.apply(&rest, &skeleton.deformations(&pose));
            for t in &lib.skin_triangles {
                for &v in t {
                    ground = ground.min(moved[v as usize].z);
                }
            }
        }
        let spine = bone("spine02");
        let axis = (spine.head.y, 0.5 * (bone("upperleg01.L").head.x - bone("upperleg01.R").head.x).abs() + 0.05);
        Ok(Self { look: look.clone(), skeleton, gait, rest, carried, triangles, closed, skin_material, hem, ground, axis, waist, shoulders })
    }

    /// Every vertex posed at `phase` of the walk cycle, in the body frame
    /// (metres, the ground at z = 0, facing -Y), and the foot point: between
    /// the ankles, on the ground. One pose serves both.
    pub fn posed(&self, lib: &Library, phase: f64) -> (Vec<Vector3<f64>>, Vector3<f64>) {
        let pose = self.gait.pose(&self.skeleton, &lib.cycle, phase);
        let deform = self.skeleton.deformations(&pose);
        let n = lib.weights.per_vertex.len();
        let mut v = lib.weights.apply(&self.rest[..n], &deform);
        v.extend(self.rest[n..].iter().zip(&self.carried).map(|(p, &b)| deform[b as usize].transform_point(&nalgebra::Point3::from(*p)).coords));
        for p in &mut v {
            p.z -= self.ground;
        }
        let ankle = |n: &str| pose[self.skeleton.find(n).expect("Gait::new checked the feet")].fixed_view::<3, 1>(0, 3).into_owned();
        let m = (ankle("foot.L") + ankle("foot.R")) * 0.5;
        (v, Vector3::new(m.x, m.y, 0.0))
    }

    /// The albedo of a surface point of `material` at rest position `p`.
    pub fn albedo(&self, material: Material, p: &Vector3<f64>) -> [f32; 3] {
        let o = &self.look.outfit;
        let fine = crate::texture::noise3(p.x as f32 * 45.0, p.y as f32 * 45.0, p.z as f32 * 45.0, o.tex_seed);
        let weave = 0.9 + 0.2 * fine;
        let base = match material {
            Material::Skin => o.skin,
            Material::Eye => [0.05, 0.04, 0.04],
            Material::Bag => o.backpack.unwrap_or([0.1; 3]),
            Material::Hair => crate::texture::scale(o.hair_colour, 0.8 + 0.4 * crate::texture::noise3(p.x as f32 * 120.0, p.y as f32 * 120.0, p.z as f32 * 30.0, o.tex_seed ^ 9)),
            Material::Shoes => o.shoes,
            Material::Bottom => {
                let k = 0.88 + 0.18 * crate::texture::noise2(p.x as f32 * 20.0, p.z as f32 * 5.0, o.tex_seed ^ 5);
                crate::texture::scale(o.bottom_colour, k)
            }
            Material::Top => self.fabric(p),
        };
        crate::texture::scale(base, weave)
    }

    fn fabric(&self, p: &Vector3<f64>) -> [f32; 3] {
        let o = &self.look.outfit;
        let (c1, c2) = (o.top_colour, o.top_colour2);
        let front = p.y < self.axis.0 - 0.03;
        // Around the body: arc length from the front centre.
        let around = (p.x).atan2(-(p.y - self.axis.0)) * self.axis.1;
        let height = (p.z - self.waist) / (self.shoulders - self.waist);
        if o.top == Top::OpenJacket && front && p.x.abs() < 0.05 && height < 0.95 && height > -0.2 {
            return c2;
        }
        let pick = |a: bool| if a { c1 } else { c2 };
        let fract = |x: f64| x - x.floor();
        match o.fabric {
            Fabric::Plain => c1,
            Fabric::Stripes(q) => pick(fract(p.z / q) < 0.55),
            Fabric::Pinstripes(q) => pick(fract(around / q) < 0.75),
            Fabric::Plaid(q) => {
                let a = fract(p.z / q) < 0.3;
                let b = fract(around / q) < 0.3;
                match (a, b) {
                    (true, true) => crate::texture::mix(c2, [0.0; 3], 0.3),
                    (true, false) | (false, true) => crate::texture::mix(c1, c2, 0.55),
                    _ => c1,
                }
            }
            Fabric::Dots(q) => {
                let (u, v) = (around / q, p.z / q);
                let (du, dv) = (fract(u) - 0.5, fract(v) - 0.5);
                pick(du * du + dv * dv > 0.09)
            }
            Fabric::Logo => pick(!(front && p.x.abs() < 0.07 && (0.55..0.8).contains(&height))),
            Fabric::TwoTone(f) => pick(height < f),
            Fabric::Text(seed) => pick(!(front && text_ink(seed, -p.x, height))),
        }
    }
}

/// A scene's people as bodies: the assets and each person's body, built once.
#[derive(Clone)]
pub struct Cast {
    pub lib: Library,
    pub bodies: Vec<std::sync::Arc<Body>>,
}

impl Cast {
    /// Builds every person's body (in parallel; the result does not depend on the threads).
    pub fn build(lib: Library, looks: &[HumanLook]) -> Result<Self, String> {
        use rayon::prelude::*;
        let bodies = looks.par_iter().map(|l| Body::build(&lib, l).map(std::sync::Arc::new)).collect::<Result<Vec<_>, String>>()?;
        Ok(Self { lib, bodies })
    }
}

impl PartialEq for Cast {
    /// The same people: the same looks (the bodies follow from them and the assets).
    fn eq(&self, other: &Self) -> bool {
        self.lib.dir == other.lib.dir && self.bodies.len() == other.bodies.len() && self.bodies.iter().zip(&other.bodies).all(|(a, b)| a.look == b.look)
    }
}

impl std::fmt::Debug for Cast {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cast").field("assets", &self.lib.dir).field("looks", &self.bodies.iter().map(|b| &b.look).collect::<Vec<_>>()).finish()
    }
}

/// Whether a chest point (`u` metres across from the centre, to the
/// wearer's right, at torso height fraction `h`) is inked by the word of
/// `seed`: four to six capitals of a 5x7 font, 8.5 mm per dot.
fn text_ink(seed: u32, u: f64, h: f64) -> bool {
    let letters = 4 + (seed % 3) as usize;
    let cell = 0.0085; // metres per font dot
    let (row0, rows) = (0.62, 0.14); // height band on the torso
    if !(row0..row0 + rows).contains(&h) {
        return false;
    }
    let width = letters as f64 * 6.0 * cell;
    let x = u + width / 2.0;
    if x < 0.0 || x >= width {
        return false;
    }
    let col = (x / cell) as usize;
    let (k, cx) = (col / 6, col % 6);
    if cx == 5 {
        return false;
    }
    let row = (((row0 + rows - h) / rows) * 7.0) as usize;
    let glyph = FONT[(crate::texture::hash3(k as i32, 3, 7, seed) as usize) % FONT.len()];
    glyph[row.min(6)] & (0x10 >> cx) != 0
}

/// Capitals of a 5x7 font, one byte per row (bit 4 the leftmost dot).
const FONT: [[u8; 7]; 12] = [
    [0x0e, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11], // A
    [0x1e, 0x11, 0x11, 0x1e, 0x11, 0x11, 0x1e], // B
    [0x0e, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0e], // C
    [0x1f, 0x10, 0x10, 0x1e, 0x10, 0x10, 0x1f], // E
    [0x11, 0x11, 0x11, 0x1f, 0x11, 0x11, 0x11], // H
    [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1f], // L
    [0x11, 0x19, 0x15, 0x13, 0x11, 0x11, 0x11], // N
    [0x0e, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e], // O
    [0x1e, 0x11, 0x11, 0x1e, 0x14, 0x12, 0x11], // R
    [0x0f, 0x10, 0x10, 0x0e, 0x01, 0x01, 0x1e], // S
    [0x1f, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04], // T
    [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0e], // U
];

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn random_people_are_adults_in_human_ranges_and_vary() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let looks: Vec<HumanLook> = (0..200).map(|i| HumanLook::random(&mut rng, i % 10 == 0)).collect();
        for l in &looks {
            let years = l.macros.age_years();
            assert!((18.0..=75.0).contains(&years), "{years}");
            assert!((l.macros.race.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            assert!(l.stride_scale == 0.0 || (1.2..1.45).contains(&l.stride_scale));
        }
        let count = |f: &dyn Fn(&HumanLook) -> bool| looks.iter().filter(|l| f(l)).count();
        assert!(count(&|l| l.macros.gender < 0.5) > 60 && count(&|l| l.macros.gender > 0.5) > 60);
        assert!(count(&|l| l.outfit.bottom == Bottom::Skirt) > 3 && count(&|l| l.outfit.hair == Hair::Long) > 10);
        assert!(count(&|l| matches!(l.outfit.fabric, Fabric::Text(_))) > 5 && count(&|l| matches!(l.outfit.fabric, Fabric::Plaid(_))) > 5);
        assert_eq!(count(&|l| l.stride_scale == 0.0), 20, "standing people");
        assert!((15..50).contains(&count(&|l| l.outfit.backpack.is_some())), "a few backpacks");
    }

    #[test]
    fn assets_missing_a_file_are_a_one_line_error_naming_it() {
        let models = tempfile::tempdir().unwrap();
        let dir = models.path().join(super::assets::ASSETS_FOLDER);
        std::fs::create_dir_all(dir.join("mpfb2/3dobjs")).unwrap();
        std::fs::write(super::assets::base_mesh(&dir), "v 0 0 0\nv 1 0 0\nv 0 1 0\ng body\nf 1 2 3\n").unwrap();
        let e = Library::load(Some(models.path())).unwrap_err();
        assert!(e.contains("rig.default.json") && !e.contains('\n'), "{e}");
    }

    #[test]
    fn a_word_is_inked_in_letters_with_gaps() {
        // Some dots inked, the gap column between letters never, nothing outside the band.
        let inked: usize = (0..200).map(|i| (-0.2 + i as f64 * 0.002, 0.69)).filter(|&(u, h)| text_ink(7, u, h)).count();
        assert!(inked > 20 && inked < 180, "{inked}");
        assert!(!text_ink(7, 0.0, 0.3) && !text_ink(7, 0.0, 0.9));
    }
}
