//! A body posed by MPFB2's walk cycle (`mpfb2/walkcycles/*.json`).
//!
//! The cycle was keyed in Blender on MPFB2's default rig with its IK
//! helpers (MPFB2 `services/righelpers/leghelpers.py` and `armhelpers.py`):
//! `*_foot_ik` and `*_hand_ik` are copies of the foot and wrist bones,
//! `*_knee_ik` and `*_elbow_ik` sit at the knee and elbow, all unparented,
//! and each limb's IK chain reaches its foot or hand target while its knee
//! or elbow reaches the other; the foot and hand copy their target's
//! rotation. The spine, neck, head, clavicles, toes and the root are keyed
//! directly. Here the keyed bones are posed as keyed ([`Skeleton::forward`])
//! and each limb is solved in closed form: the two segments (hip to knee,
//! knee to ankle) reach the target exactly when they can, bending in the
//! plane of the hip, the target and the knee target; a target out of reach
//! straightens the limb towards it. That is not Blender's iterative solver,
//! but it meets the same targets, which is what the keys specify.
//!
//! The cycle moves the body forward (-Y) by one stride and, because its
//! root was keyed along a slightly tilted bone, also drifts a few
//! centimetres up; [`Gait`] removes each key's drift over the cycle, so the
//! pose is periodic in a body frame that stays at the origin, and says the
//! stride: a person walking `stride` per cycle keeps the stance foot still on
//! the ground. Limb offsets are scaled to the person's limbs, and the steps'
//! length can be scaled (`stride_scale`) for faster walkers.

use nalgebra::{Matrix3, Matrix4, Rotation3, Unit, Vector3};

use super::fcurve::Animation;
use super::rig::{affine, euler_xyz, rest_matrix, rigid_inverse, Skeleton};

/// Shoulder-to-wrist length (m) of MakeHuman's default body, which the
/// cycle's `arm_length` metadata states (0.4473); hip-to-ankle of the same
/// body is this project's measure for legs (the metadata's `leg_length`,
/// 0.7645, is measured some other way).
pub const DEFAULT_LEG: f64 = 0.8006;

/// One limb: its bones (upper pair, lower pair, end) and its IK targets.
#[derive(Clone, Debug)]
struct Limb {
    upper: usize,
    upper_end: usize,
    lower: usize,
    lower_end: usize,
    end: usize,
    /// Rest frames of the end target (a copy of the end bone) and of the knee/elbow target.
    target_rest: Matrix4<f64>,
    pole_rest: Matrix4<f64>,
    target: String,
    pole: String,
    /// A leg (standing people keep their feet flat where they stand).
    leg: bool,
    /// Scale of this limb's location keys (the person's limb over the default body's).
    scale: f64,
    l1: f64,
    l2: f64,
}

/// The keyed bone the cycle names and the rig bones it drives (the cycle's
/// rig has one toe bone per foot; this rig's first bone of every toe takes it).
fn driven(skeleton: &Skeleton, bone: &str) -> Vec<usize> {
    if let Some(side) = bone.strip_prefix("toe1-1.") {
        return (1..=5).filter_map(|t| skeleton.find(&format!("toe{t}-1.{side}"))).collect();
    }
    skeleton.find(bone).into_iter().collect()
}

/// A skeleton and a walk cycle, ready to pose at any phase.
#[derive(Clone, Debug)]
pub struct Gait {
    limbs: Vec<Limb>,
    root_scale: f64,
    /// First and last key frames of the cycle.
    range: (f64, f64),
    /// The root's forward advance over the cycle (m, scaled to the legs).
    stride: f64,
    stride_scale: f64,
}

fn translation(m: &Matrix4<f64>) -> Vector3<f64> {
    m.fixed_view::<3, 1>(0, 3).into_owned()
}
fn rotation(m: &Matrix4<f64>) -> Matrix3<f64> {
    m.fixed_view::<3, 3>(0, 0).into_owned()
}

/// The shortest rotation taking direction `a` to direction `b`.
fn between(a: Vector3<f64>, b: Vector3<f64>) -> Matrix3<f64> {
    Rotation3::rotation_between(&a, &b)
        .unwrap_or_else(|| {
            // Opposite directions: half a turn about any perpendicular.
            let p = if a.x.abs() < 0.9 { a.cross(&Vector3::x()) } else { a.cross(&Vector3::y()) };
            Rotation3::from_axis_angle(&Unit::new_normalize(p), std::f64::consts::PI)
        })
        .into_inner()
}

impl Gait {
    /// Prepares `skeleton` (placed on the person's body) for `cycle`.
    /// `stride_scale` lengthens (over 1) or shortens the steps; 0 keeps the
    /// feet under the hips (a person standing).
    pub fn new(skeleton: &Skeleton, cycle: &Animation, stride_scale: f64) -> Result<Self, String> {
        let bone = |n: &str| skeleton.find(n).ok_or_else(|| format!("the rig has no bone {n}"));
        let head = |i: usize| skeleton.bones[i].head;
        let tail = |i: usize| skeleton.bones[i].tail;
        let leg = (head(bone("upperleg01.L")?) - head(bone("foot.L")?)).norm();
        let arm = (head(bone("upperarm01.L")?) - head(bone("wrist.L")?)).norm();
        let leg_scale = leg / DEFAULT_LEG;
        let arm_scale = arm / cycle.meta_f64("arm_length").unwrap_or(0.4473);
        let mut limbs = Vec::new();
        for (side, s) in [("L", "left"), ("R", "right")] {
            for (upper, upper_end, lower, lower_end, end, target, pole, scale) in [
                ("upperleg01", "upperleg02", "lowerleg01", "lowerleg02", "foot", "foot_ik", "knee_ik", leg_scale),
                ("upperarm01", "upperarm02", "lowerarm01", "lowerarm02", "wrist", "hand_ik", "elbow_ik", arm_scale),
            ] {
                let (u, ue, l, le, e) = (
                    bone(&format!("{upper}.{side}"))?,
                    bone(&format!("{upper_end}.{side}"))?,
                    bone(&format!("{lower}.{side}"))?,
                    bone(&format!("{lower_end}.{side}"))?,
                    bone(&format!("{end}.{side}"))?,
                );
                // MPFB2: the knee/elbow target's head is at the upper pair's tail, pointing on along it, roll 0.
                let pole_rest = rest_matrix(tail(ue), tail(ue) + (tail(ue) - head(ue)), 0.0);
                limbs.push(Limb {
                    upper: u,
                    upper_end: ue,
                    lower: l,
                    lower_end: le,
                    end: e,
                    target_rest: skeleton.bones[e].rest,
                    pole_rest,
                    target: format!("{s}_{target}"),
                    pole: format!("{s}_{pole}"),
                    leg: end == "foot",
                    scale,
                    l1: (tail(ue) - head(u)).norm(),
                    l2: (tail(le) - head(l)).norm(),
                });
            }
        }
        let root = bone("root")?;
        let (a, b) = cycle.range;
        if b <= a {
            return Err("the walk cycle has a single key frame".into());
        }
        // The stride: the root's forward advance over the cycle, in armature space.
        let adv = |name: &str, rest: &Matrix4<f64>, scale: f64| -> Vector3<f64> {
            let d = Vector3::from(cycle.sample(name, "location", b).unwrap_or_default()) - Vector3::from(cycle.sample(name, "location", a).unwrap_or_default());
            rotation(rest) * d * scale
        };
        let stride = -adv("root", &skeleton.bones[root].rest, leg_scale).y;
        if stride.is_nan() || stride <= 0.0 {
            return Err("the walk cycle's root does not move forward".into());
        }
        Ok(Self { limbs, root_scale: leg_scale, range: (a, b), stride, stride_scale })
    }

    /// The distance the body walks per cycle (m): the cycle's stride,
    /// scaled to the legs and by `stride_scale`.
    pub fn stride(&self) -> f64 {
        self.stride * self.stride_scale
    }

    /// Pose matrices (armature space, the body frame at the origin) at
    /// `phase` in [0, 1) of the cycle.
    pub fn pose(&self, skeleton: &Skeleton, cycle: &Animation, phase: f64) -> Vec<Matrix4<f64>> {
        let (a, b) = self.range;
        let phase = phase.rem_euclid(1.0);
        let frame = a + phase * (b - a);
        let n = skeleton.bones.len();
        let mut basis = vec![Matrix4::identity(); n];
        let forward = Vector3::new(0.0, -1.0, 0.0);
        // A location key (in its bone's rest frame) without its drift over the
        // cycle: periodic, the forward progress removed. Scaled to the limb.
        let location = |name: &str, scale: f64| -> Option<Vector3<f64>> {
            let at = |f: f64| Vector3::from(cycle.sample(name, "location", f).unwrap_or_default());
            cycle.sample(name, "location", frame)?;
            Some((at(frame) - (at(b) - at(a)) * phase) * scale)
        };
        // Keyed bones (not the limbs' targets): rotation as keyed, location scaled to the legs.
        for (name, channels) in &cycle.bones {
            for i in driven(skeleton, name) {
                let rot = channels.contains_key("rotation_euler").then(|| cycle.sample(name, "rotation_euler", frame).unwrap_or_default());
                let mut m = affine(rot.map(euler_xyz).unwrap_or_else(Matrix3::identity), Vector3::zeros());
                if let Some(local) = location(name, self.root_scale) {
                    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&local);
                }
                basis[i] = m;
            }
        }
        let mut pose = skeleton.forward(&basis);
        // The forward coordinate of a target relative to the body, scaled by the steps.
        let step = |p: Vector3<f64>| -> Vector3<f64> { p + forward * (forward.dot(&p) * (self.stride_scale - 1.0)) };
        for limb in &self.limbs {
            let target_at = |name: &str, rest: &Matrix4<f64>| -> Vector3<f64> {
                let offset = location(name, limb.scale).unwrap_or_default();
                step(translation(rest) + rotation(rest) * offset)
            };
            // Someone standing (no steps) stands on both feet: each where it is at rest,
            // flat, the knee bending forward; the arms and the body keep the cycle's sway.
            let standing = self.stride_scale == 0.0 && limb.leg;
            let (target, pole) = if standing {
                (translation(&limb.target_rest), translation(&limb.pole_rest) + forward * 0.2)
            } else {
                (target_at(&limb.target, &limb.target_rest), target_at(&limb.pole, &limb.pole_rest))
            };
            let hip = translation(&pose[limb.upper]);
            let d = target - hip;
            let dist = d.norm().clamp((limb.l1 - limb.l2).abs() + 1e-6, limb.l1 + limb.l2 - 1e-6);
            let dir = d.normalize();
            let along = (limb.l1 * limb.l1 + dist * dist - limb.l2 * limb.l2) / (2.0 * dist);
            let up = (limb.l1 * limb.l1 - along * along).max(0.0).sqrt();
            let to_pole = pole - hip;
            let mut bend = to_pole - dir * to_pole.dot(&dir);
            if bend.norm() < 1e-9 {
                bend = dir.cross(&Vector3::x());
            }
            let knee = hip + dir * along + bend.normalize() * up;
            let ankle = knee + (target - knee).normalize() * limb.l2;
            // Turn the upper pair about the hip so that its far end meets the knee.
            let set = |pose: &mut Vec<Matrix4<f64>>, basis: &mut Vec<Matrix4<f64>>, bone: usize, want: Matrix4<f64>| {
                let parent = match skeleton.bones[bone].parent {
                    Some(p) => pose[p] * rigid_inverse(&skeleton.bones[p].rest) * skeleton.bones[bone].rest,
                    None => skeleton.bones[bone].rest,
                };
                basis[bone] = rigid_inverse(&parent) * want;
                *pose = skeleton.forward(basis);
            };
            let far = |pose: &[Matrix4<f64>], bone: usize| pose[bone].transform_point(&nalgebra::Point3::new(0.0, (skeleton.bones[bone].tail - skeleton.bones[bone].head).norm(), 0.0)).coords;
            let turn = |m: &Matrix4<f64>, pivot: Vector3<f64>, r: Matrix3<f64>| affine(Matrix3::identity(), pivot) * affine(r, Vector3::zeros()) * affine(Matrix3::identity(), -pivot) * m;
            let r1 = between(far(&pose, limb.upper_end) - hip, knee - hip);
            let want = turn(&pose[limb.upper], hip, r1);
            set(&mut pose, &mut basis, limb.upper, want);
            let r2 = between(far(&pose, limb.lower_end) - knee, ankle - knee);
            let want = turn(&pose[limb.lower], knee, r2);
            set(&mut pose, &mut basis, limb.lower, want);
            // The end copies its target's rotation (MPFB2's COPY_ROTATION), at the chain's end.
            let rot = if standing { Matrix3::identity() } else { cycle.sample(&limb.target, "rotation_euler", frame).map(euler_xyz).unwrap_or_else(Matrix3::identity) };
            let end_pos = translation(&pose[limb.end]);
            let want = affine(rotation(&limb.target_rest) * rot, end_pos);
            set(&mut pose, &mut basis, limb.end, want);
        }
        pose
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn between_turns_one_direction_onto_another() {
        for (a, b) in [(Vector3::x(), Vector3::y()), (Vector3::z(), -Vector3::z()), (Vector3::new(1.0, 2.0, 3.0), Vector3::new(-1.0, 0.5, 0.0))] {
            let r = between(a, b);
            assert!((r * a.normalize() - b.normalize()).norm() < 1e-9 && (r.determinant() - 1.0).abs() < 1e-9);
        }
    }
}
