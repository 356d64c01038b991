//! Linear-blend skinning with MPFB2's weights
//! (`mpfb2/rigs/standard/weights.default.json`: per bone, `[vertex, weight]`
//! pairs): a vertex moves by the weighted mean of its bones' deformations
//! (`pose * rest⁻¹`), the weights normalised to sum to one, as Blender's
//! armature modifier does; a vertex no bone holds stays where it is.

use std::path::Path;

use nalgebra::{Matrix4, Point3, Vector3};

use super::rig::Skeleton;

/// Each vertex's bones and normalised weights.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Weights {
    /// `per_vertex[v]`: `(bone index in the skeleton, weight)`.
    pub per_vertex: Vec<Vec<(u16, f32)>>,
}

impl Weights {
    /// Reads a weights file for a skeleton and a mesh of `vertices`; an
    /// error is one line naming the file. Bones the skeleton lacks are an
    /// error; zero weights are dropped.
    pub fn read(path: &Path, skeleton: &Skeleton, vertices: usize) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::parse(&text, skeleton, vertices).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Parses weights JSON (`{"weights": {bone: [[vertex, weight], ...]}}`).
    pub fn parse(text: &str, skeleton: &Skeleton, vertices: usize) -> Result<Self, String> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        let bones = v.get("weights").and_then(|w| w.as_object()).ok_or("no \"weights\" object")?;
        let mut per_vertex: Vec<Vec<(u16, f32)>> = vec![Vec::new(); vertices];
        for (name, list) in bones {
            let b = skeleton.find(name).ok_or_else(|| format!("bone {name} is not in the rig"))?;
            for pair in list.as_array().ok_or_else(|| format!("bone {name}: not a list"))? {
                let (i, w) = pair
                    .as_array()
                    .filter(|p| p.len() == 2)
                    .and_then(|p| Some((p[0].as_u64()?, p[1].as_f64()?)))
                    .ok_or_else(|| format!("bone {name}: {pair} is not [vertex, weight]"))?;
                if i as usize >= vertices {
                    return Err(format!("bone {name}: vertex {i} is not among the mesh's {vertices}"));
                }
                if !(w.is_finite() && w >= 0.0) {
                    return Err(format!("bone {name}: vertex {i} has weight {w}"));
                }
                if w > 0.0 {
                    per_vertex[i as usize].push((b as u16, w as f32));
                }
            }
        }
        for list in &mut per_vertex {
            let sum: f32 = list.iter().map(|p| p.1).sum();
            for p in list.iter_mut() {
                p.1 /= sum;
            }
            list.sort_by_key(|p| p.0);
        }
        Ok(Self { per_vertex })
    }

    /// The bone holding most of each vertex (`None` where no bone does).
    pub fn dominant(&self) -> Vec<Option<u16>> {
        self.per_vertex.iter().map(|l| l.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map(|p| p.0)).collect()
    }

    /// Skins `rest` positions (armature space) by the bones' `deformations`
    /// ([`Skeleton::deformations`]).
    pub fn apply(&self, rest: &[Vector3<f64>], deformations: &[Matrix4<f64>]) -> Vec<Vector3<f64>> {
        rest.iter()
            .zip(&self.per_vertex)
            .map(|(p, list)| {
                if list.is_empty() {
                    return *p;
                }
                let mut m = Matrix4::zeros();
                for &(b, w) in list {
                    m += deformations[b as usize] * w as f64;
                }
                m.transform_point(&Point3::from(*p)).coords
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::human::obj::Mesh;
    use crate::human::rig::{affine, euler_xyz, RigSpec};

    #[test]
    fn one_bone_rotation_moves_its_vertices_by_their_weights() {
        // A leg: "thigh" from the hip (0,0,1) down to the knee (0,0,0.5), "shin" on to the foot (0,0,0).
        let rig = RigSpec::parse(
            r#"{"thigh": {"head": {"strategy": "VERTEX", "vertex_index": 0, "default_position": [0,0,1]},
                           "tail": {"strategy": "VERTEX", "vertex_index": 1, "default_position": [0,0,0.5]}, "parent": "", "roll": 0},
                "shin": {"head": {"strategy": "VERTEX", "vertex_index": 1, "default_position": [0,0,0.5]},
                         "tail": {"strategy": "VERTEX", "vertex_index": 2, "default_position": [0,0,0]}, "parent": "thigh", "roll": 0}}"#,
        )
        .unwrap();
        // MakeHuman units: decimetres, Y up.
        let mesh = Mesh::parse("v 0 10 0\nv 0 5 0\nv 0 0 0\nv 1 2.5 0\n").unwrap();
        let s = rig.place(&mesh, &mesh.positions).unwrap();
        let w = Weights::parse(r#"{"weights": {"thigh": [[0, 1.0], [1, 0.75], [3, 0.5]], "shin": [[1, 0.25], [2, 2.0], [3, 1.5]]}}"#, &s, 4).unwrap();
        assert_eq!(w.per_vertex[3], vec![(0, 0.25), (1, 0.75)], "normalised");
        assert_eq!(w.dominant(), vec![Some(0), Some(0), Some(1), Some(1)]);
        // Bend the thigh forward 90 degrees about its local X. The thigh points
        // down (-Z), so its local X is world X and its local Z is world +Y;
        // +90 about X takes the bone's Y (down) to its Z (+Y): the leg swings to +Y.
        let basis = [affine(euler_xyz([std::f64::consts::FRAC_PI_2, 0.0, 0.0]), Vector3::zeros()), Matrix4::identity()];
        let pose = s.forward(&basis);
        let rest: Vec<Vector3<f64>> = mesh.positions.iter().map(|p| crate::human::rig::to_armature(*p)).collect();
        let moved = w.apply(&rest, &s.deformations(&pose));
        // By hand: the hip stays; knee and foot turn about the hip to (0, 0.5, 1) and (0, 1, 1);
        // the fourth vertex (0.1, 0, 0.25) is 1/4 thigh-carried, (0.1, 0.75, 1), and 3/4 shin-carried, which is the same rigid turn: (0.1, 0.75, 1).
        let want = [Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.0, 0.5, 1.0), Vector3::new(0.0, 1.0, 1.0), Vector3::new(0.1, 0.75, 1.0)];
        for (m, w) in moved.iter().zip(want) {
            assert!((m - w).norm() < 1e-12, "{m} vs {w}");
        }
        // Now bend only the shin back by 90: vertices held by the shin turn about the knee (0, 0.5, 1).
        let basis = [basis[0], affine(euler_xyz([-std::f64::consts::FRAC_PI_2, 0.0, 0.0]), Vector3::zeros())];
        let moved = w.apply(&rest, &s.deformations(&s.forward(&basis)));
        // The foot at (0,1,1) turns about the knee by -90 about X: back down to (0, 0.5, 0.5).
        assert!((moved[2] - Vector3::new(0.0, 0.5, 0.5)).norm() < 1e-12, "{}", moved[2]);
        // The fourth vertex blends: thigh-only (0.1, 0.75, 1) at 1/4, shin (0.1, 0.5, 0.75) at 3/4.
        let blend = Vector3::new(0.1, 0.75, 1.0) * 0.25 + Vector3::new(0.1, 0.5, 0.75) * 0.75;
        assert!((moved[3] - blend).norm() < 1e-12, "{}", moved[3]);
        for (text, want) in [
            (r#"{"weights": {"hip": [[0, 1]]}}"#, "bone hip is not in the rig"),
            (r#"{"weights": {"thigh": [[9, 1]]}}"#, "vertex 9 is not among"),
            (r#"{"weights": {"thigh": [[0, -1]]}}"#, "has weight -1"),
            (r#"{"weights": {"thigh": [0]}}"#, "is not [vertex, weight]"),
        ] {
            assert!(Weights::parse(text, &s, 4).unwrap_err().contains(want), "{text}");
        }
    }
}
