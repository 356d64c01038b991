//! MPFB2's rig (`mpfb2/rigs/standard/rig.default.json`): each bone's head and
//! tail are placed on the shaped body (the mean of a joint cube's vertices,
//! one vertex, or the mean of listed vertices), with the bone's roll and
//! parent; the rest and pose matrices follow Blender's bone conventions, in
//! which the rig and the walk cycle were made.
//!
//! Coordinates are the armature's, as in Blender: metres, Z up, the body
//! facing -Y, origin near the pelvis. [`to_armature`] converts MakeHuman's
//! mesh units (decimetres, Y up, facing +Z).

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Rotation3, Unit, Vector3};

use super::obj::Mesh;

/// A MakeHuman mesh position (decimetres, Y up) in armature space (metres, Z up, facing -Y).
pub fn to_armature(p: [f64; 3]) -> Vector3<f64> {
    Vector3::new(p[0], -p[2], p[1]) * 0.1
}

/// Where a bone end is placed on the body.
#[derive(Clone, Debug, PartialEq)]
pub enum Placement {
    /// The mean of a joint cube's vertices (`joint-*` group of the base mesh).
    Cube(String),
    Vertex(u32),
    Mean(Vec<u32>),
}

/// One bone of the rig file.
#[derive(Clone, Debug, PartialEq)]
pub struct BoneSpec {
    pub name: String,
    pub parent: Option<String>,
    pub head: Placement,
    pub tail: Placement,
    /// Roll about the bone's axis, radians.
    pub roll: f64,
    /// Where the file says the ends are on MakeHuman's default body.
    pub default_head: Vector3<f64>,
    pub default_tail: Vector3<f64>,
}

/// A rig file: its bones, parents before children.
#[derive(Clone, Debug, PartialEq)]
pub struct RigSpec {
    pub bones: Vec<BoneSpec>,
}

/// A placed bone.
#[derive(Clone, Debug, PartialEq)]
pub struct Bone {
    pub name: String,
    /// Index of the parent in [`Skeleton::bones`] (always before the bone).
    pub parent: Option<usize>,
    pub head: Vector3<f64>,
    pub tail: Vector3<f64>,
    pub roll: f64,
    /// Rest matrix in armature space (Blender's `bone.matrix_local`).
    pub rest: Matrix4<f64>,
}

/// The rig placed on one body.
#[derive(Clone, Debug, PartialEq)]
pub struct Skeleton {
    pub bones: Vec<Bone>,
    index: HashMap<String, usize>,
}

fn vec3(v: &serde_json::Value) -> Option<Vector3<f64>> {
    let a = v.as_array()?;
    (a.len() == 3).then_some(())?;
    Some(Vector3::new(a[0].as_f64()?, a[1].as_f64()?, a[2].as_f64()?))
}

fn placement(v: &serde_json::Value) -> Result<(Placement, Vector3<f64>), String> {
    let default = v.get("default_position").and_then(vec3).ok_or("no default_position of three numbers")?;
    let p = match v.get("strategy").and_then(|s| s.as_str()) {
        Some("CUBE") => Placement::Cube(v.get("cube_name").and_then(|s| s.as_str()).ok_or("CUBE without cube_name")?.to_string()),
        Some("VERTEX") => Placement::Vertex(v.get("vertex_index").and_then(|i| i.as_u64()).ok_or("VERTEX without vertex_index")? as u32),
        Some("MEAN") => {
            let list = v.get("vertex_indices").and_then(|l| l.as_array()).ok_or("MEAN without vertex_indices")?;
            let idx: Option<Vec<u32>> = list.iter().map(|i| i.as_u64().map(|i| i as u32)).collect();
            Placement::Mean(idx.filter(|l| !l.is_empty()).ok_or("MEAN with bad vertex_indices")?)
        }
        other => return Err(format!("unknown placement strategy {other:?}")),
    };
    Ok((p, default))
}

impl RigSpec {
    /// Reads a rig file; an error is one line naming the file (and bone).
    pub fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::parse(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Parses rig JSON (an object of bones by name).
    pub fn parse(text: &str) -> Result<Self, String> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        let obj = v.as_object().ok_or("not an object of bones")?;
        let mut specs = Vec::new();
        for (name, b) in obj {
            let err = |e: String| format!("bone {name}: {e}");
            let (head, default_head) = placement(b.get("head").ok_or_else(|| err("no head".into()))?).map_err(err)?;
            let (tail, default_tail) = placement(b.get("tail").ok_or_else(|| err("no tail".into()))?).map_err(err)?;
            let parent = b.get("parent").and_then(|p| p.as_str()).filter(|p| !p.is_empty()).map(str::to_string);
            let roll = b.get("roll").and_then(|r| r.as_f64()).ok_or_else(|| err("no roll".into()))?;
            specs.push(BoneSpec { name: name.clone(), parent, head, tail, roll, default_head, default_tail });
        }
        // Parents before children (the file is alphabetical).
        let mut ordered: Vec<BoneSpec> = Vec::with_capacity(specs.len());
        let mut placed: HashMap<String, ()> = HashMap::new();
        while !specs.is_empty() {
            let before = specs.len();
            let mut rest = Vec::new();
            for s in specs {
                if s.parent.as_ref().is_none_or(|p| placed.contains_key(p)) {
                    placed.insert(s.name.clone(), ());
                    ordered.push(s);
                } else {
                    rest.push(s);
                }
            }
            if rest.len() == before {
                return Err(format!("bone {}: its parent {} is missing or in a cycle", rest[0].name, rest[0].parent.as_deref().unwrap_or("")));
            }
            specs = rest;
        }
        Ok(Self { bones: ordered })
    }

    /// Places the bones on a body: `positions` are the shaped mesh's (in the
    /// file's units), `mesh` gives the joint cubes' vertices.
    pub fn place(&self, mesh: &Mesh, positions: &[[f64; 3]]) -> Result<Skeleton, String> {
        let cubes = cube_vertices(mesh);
        let at = |p: &Placement| -> Result<Vector3<f64>, String> {
            let mean = |idx: &[u32]| -> Result<Vector3<f64>, String> {
                let mut s = Vector3::zeros();
                for &i in idx {
                    s += to_armature(*positions.get(i as usize).ok_or_else(|| format!("vertex {i} is not among the mesh's {}", positions.len()))?);
                }
                Ok(s / idx.len() as f64)
            };
            match p {
                Placement::Vertex(i) => mean(&[*i]),
                Placement::Mean(idx) => mean(idx),
                Placement::Cube(c) => mean(cubes.get(c.as_str()).ok_or_else(|| format!("the mesh has no joint cube {c}"))?),
            }
        };
        let mut bones: Vec<Bone> = Vec::with_capacity(self.bones.len());
        let mut index = HashMap::new();
        for s in &self.bones {
            let (head, tail) = (at(&s.head).map_err(|e| format!("bone {}: {e}", s.name))?, at(&s.tail).map_err(|e| format!("bone {}: {e}", s.name))?);
            let parent = s.parent.as_ref().map(|p| index[p]);
            let rest = rest_matrix(head, tail, s.roll);
            index.insert(s.name.clone(), bones.len());
            bones.push(Bone { name: s.name.clone(), parent, head, tail, roll: s.roll, rest });
        }
        Ok(Skeleton { bones, index })
    }
}

/// Each `joint-*` group's vertices (distinct, ascending).
pub fn cube_vertices(mesh: &Mesh) -> HashMap<&str, Vec<u32>> {
    let mut out: HashMap<&str, Vec<u32>> = HashMap::new();
    for f in &mesh.faces {
        let g = mesh.groups[f.group].as_str();
        if g.starts_with("joint-") {
            out.entry(g).or_default().extend(&f.vertices);
        }
    }
    for v in out.values_mut() {
        v.sort_unstable();
        v.dedup();
    }
    out
}

/// A bone's rotation from its direction and roll: Blender's
/// `vec_roll_to_mat3_normalized` (source/blender/blenkernel/intern/armature.cc,
/// Blender 4.x): the rotation that takes +Y to the bone's direction by the
/// shortest arc (symmetric about Z when the direction is -Y), then the roll
/// about the direction.
pub fn bone_rotation(direction: Vector3<f64>, roll: f64) -> Matrix3<f64> {
    let n = direction.normalize();
    let (x, y, z) = (n.x, n.y, n.z);
    const SAFE: f64 = 6.1e-3;
    const CRITICAL: f64 = 2.5e-4;
    let mut theta = 1.0 + y;
    let alt = x * x + z * z;
    let b = if theta > SAFE || alt > CRITICAL * CRITICAL {
        if theta <= SAFE {
            // Near -Y: 1 + y loses precision; the series of sqrt from x and z instead.
            theta = alt * 0.5 + alt * alt * 0.125;
        }
        Matrix3::new(1.0 - x * x / theta, x, -x * z / theta, -x, y, -z, -x * z / theta, z, 1.0 - z * z / theta)
    } else {
        Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0))
    };
    Rotation3::from_axis_angle(&Unit::new_unchecked(n), roll).into_inner() * b
}

/// A bone's rest matrix: its rotation and its head.
pub fn rest_matrix(head: Vector3<f64>, tail: Vector3<f64>, roll: f64) -> Matrix4<f64> {
    affine(bone_rotation(tail - head, roll), head)
}

/// The 4x4 of a rotation and a translation.
pub fn affine(r: Matrix3<f64>, t: Vector3<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    m
}

/// A rigid transform's inverse.
pub fn rigid_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let r = m.fixed_view::<3, 3>(0, 0).transpose();
    let t = -(r * m.fixed_view::<3, 1>(0, 3));
    affine(r, t)
}

/// Blender's Euler rotation in `XYZ` order (X applied first: `Rz Ry Rx`).
pub fn euler_xyz(e: [f64; 3]) -> Matrix3<f64> {
    let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), e[0]);
    let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), e[1]);
    let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), e[2]);
    (rz * ry * rx).into_inner()
}

impl Skeleton {
    /// The bone's index by name.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    /// Pose matrices (armature space) from each bone's local transform
    /// `basis` (Blender's `matrix_basis`: location, rotation in the bone's
    /// rest frame): `pose = parent_pose * parent_rest⁻¹ * rest * basis`, as
    /// Blender computes bones that inherit rotation and use local location.
    pub fn forward(&self, basis: &[Matrix4<f64>]) -> Vec<Matrix4<f64>> {
        let mut pose: Vec<Matrix4<f64>> = Vec::with_capacity(self.bones.len());
        for (b, m) in self.bones.iter().zip(basis) {
            let p = match b.parent {
                Some(p) => pose[p] * rigid_inverse(&self.bones[p].rest) * b.rest * m,
                None => b.rest * m,
            };
            pose.push(p);
        }
        pose
    }

    /// Each bone's deformation `pose * rest⁻¹` (what skinning applies).
    pub fn deformations(&self, pose: &[Matrix4<f64>]) -> Vec<Matrix4<f64>> {
        self.bones.iter().zip(pose).map(|(b, p)| p * rigid_inverse(&b.rest)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RIG: &str = r#"{
        "upper": {"head": {"strategy": "VERTEX", "vertex_index": 0, "default_position": [0, 0, 0]},
                  "tail": {"strategy": "CUBE", "cube_name": "joint-knee", "default_position": [0, 0, -1]},
                  "parent": "root", "roll": 0.0},
        "root": {"head": {"strategy": "MEAN", "vertex_indices": [0, 1], "default_position": [0, 0, 0]},
                 "tail": {"strategy": "VERTEX", "vertex_index": 0, "default_position": [0, 0, 0]},
                 "parent": "", "roll": 0.5}
    }"#;

    #[test]
    fn bones_are_ordered_parents_first_and_placed_on_the_body() {
        let rig = RigSpec::parse(RIG).unwrap();
        assert_eq!(rig.bones.iter().map(|b| b.name.as_str()).collect::<Vec<_>>(), ["root", "upper"]);
        let mesh = Mesh::parse("v 0 10 0\nv 0 10 -2\nv 0 0 0\nv 1 0 0\nv 1 0 1\ng joint-knee\nf 3 4 5\n").unwrap();
        let positions = mesh.positions.clone();
        // Decimetres with Y up become metres with Z up, facing -Y.
        assert!((to_armature([1.0, 2.0, 3.0]) - Vector3::new(0.1, -0.3, 0.2)).norm() < 1e-12);
        let s = rig.place(&mesh, &positions).unwrap();
        assert_eq!(s.bones[1].parent, Some(0));
        assert!((s.bones[0].head - Vector3::new(0.0, 0.1, 1.0)).norm() < 1e-12, "mean of two vertices");
        assert!((s.bones[1].tail - Vector3::new(2.0 / 30.0, -1.0 / 30.0, 0.0)).norm() < 1e-12, "mean of the cube");
        let bad = RigSpec::parse(r#"{"a": {"head": {"strategy": "CUBE", "cube_name": "joint-x", "default_position": [0,0,0]}, "tail": {"strategy": "VERTEX", "vertex_index": 9, "default_position": [0,0,0]}, "parent": "", "roll": 0}}"#).unwrap();
        assert_eq!(bad.place(&mesh, &positions).unwrap_err(), "bone a: the mesh has no joint cube joint-x");
        assert!(RigSpec::parse(r#"{"a": {"head": {}, "tail": {}, "parent": "b", "roll": 0}}"#).unwrap_err().starts_with("bone a: "));
        assert!(RigSpec::parse(r#"{"a": {"head": {"strategy": "VERTEX", "vertex_index": 0, "default_position": [0,0,0]}, "tail": {"strategy": "VERTEX", "vertex_index": 1, "default_position": [0,0,0]}, "parent": "b", "roll": 0}}"#)
            .unwrap_err()
            .contains("parent b is missing"));
    }

    #[test]
    fn bone_frames_follow_blender() {
        // Along +Y: the identity; a roll of 90 degrees turns X to -Z (right hand about Y).
        assert!((bone_rotation(Vector3::y(), 0.0) - Matrix3::identity()).norm() < 1e-12);
        let r = bone_rotation(Vector3::y(), std::f64::consts::FRAC_PI_2);
        assert!((r * Vector3::x() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        // Straight down (a leg): Y to -Z by the shortest arc, about X, so local Z is +Y.
        let r = bone_rotation(-Vector3::z(), 0.0);
        assert!((r * Vector3::y() + Vector3::z()).norm() < 1e-12 && (r * Vector3::z() - Vector3::y()).norm() < 1e-12 && (r * Vector3::x() - Vector3::x()).norm() < 1e-12);
        // Exactly -Y: Blender's symmetric choice about Z.
        let r = bone_rotation(-Vector3::y(), 0.0);
        assert!((r - Matrix3::from_diagonal(&Vector3::new(-1.0, -1.0, 1.0))).norm() < 1e-12);
        // Always a rotation whose Y is the direction.
        let d = Vector3::new(0.3, -0.9, 0.2);
        let r = bone_rotation(d, 0.7);
        assert!((r * Vector3::y() - d.normalize()).norm() < 1e-12 && (r.transpose() * r - Matrix3::identity()).norm() < 1e-12 && (r.determinant() - 1.0).abs() < 1e-12);
        // Euler XYZ applies X first.
        let e = euler_xyz([std::f64::consts::FRAC_PI_2, 0.0, std::f64::consts::FRAC_PI_2]);
        assert!((e * Vector3::y() - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12, "X takes Y to Z, then Z leaves it");
        assert!((e * Vector3::x() - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn a_child_follows_its_parents_rotation() {
        // Two bones along +Z: rotating the parent 90 degrees about its local X carries the child's head.
        let rest0 = rest_matrix(Vector3::zeros(), Vector3::z(), 0.0);
        let rest1 = rest_matrix(Vector3::z(), Vector3::z() * 2.0, 0.0);
        let s = Skeleton {
            bones: vec![
                Bone { name: "a".into(), parent: None, head: Vector3::zeros(), tail: Vector3::z(), roll: 0.0, rest: rest0 },
                Bone { name: "b".into(), parent: Some(0), head: Vector3::z(), tail: Vector3::z() * 2.0, roll: 0.0, rest: rest1 },
            ],
            index: HashMap::from([("a".to_string(), 0), ("b".to_string(), 1)]),
        };
        let rot = affine(euler_xyz([std::f64::consts::FRAC_PI_2, 0.0, 0.0]), Vector3::zeros());
        let pose = s.forward(&[rot, Matrix4::identity()]);
        // The bone's local X is world X (Z bone: shortest arc from Y about X); +90 about X takes Z to -Y.
        let head_b = pose[1].transform_point(&nalgebra::Point3::origin());
        assert!((head_b.coords - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12, "{head_b}");
        let d = s.deformations(&pose);
        assert!((d[1].transform_point(&nalgebra::Point3::new(0.0, 0.0, 2.0)).coords - Vector3::new(0.0, -2.0, 0.0)).norm() < 1e-12);
    }
}
