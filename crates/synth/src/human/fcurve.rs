//! Blender F-curves as MPFB2 exports them (`mpfb2/walkcycles/*.json`,
//! written by MPFB2's `AnimationService.get_key_frames_as_dict`): per bone,
//! per key frame, per channel (`location`, `rotation_euler`, `scale`) three
//! values, each with its key's interpolation and its left and right Bezier
//! handles as absolute `(frame, value)` points.
//!
//! Evaluation follows Blender's `fcurve_eval_keyframes`
//! (source/blender/blenkernel/intern/fcurve.cc, Blender 4.x) for `BEZIER`
//! keys: between two keys the cubic through the first key, its right
//! handle, the next key's left handle and the next key, its handles first
//! shortened so that the curve stays a function of the frame
//! (`BKE_fcurve_correct_bezpart`), then solved for the frame; before the
//! first key and after the last the end value (constant extrapolation).
//! `LINEAR` and `CONSTANT` keys are interpolated as they say.

use std::collections::BTreeMap;
use std::path::Path;

/// How the segment after a key is interpolated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Interpolation {
    Bezier,
    Linear,
    Constant,
}

/// One key: its frame and value and its handles (absolute frame and value).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Key {
    pub frame: f64,
    pub value: f64,
    pub left: [f64; 2],
    pub right: [f64; 2],
    pub interpolation: Interpolation,
}

/// One animated value (one component of a channel), keys in frame order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FCurve {
    pub keys: Vec<Key>,
}

impl FCurve {
    /// The value at `frame`.
    pub fn eval(&self, frame: f64) -> f64 {
        let k = &self.keys;
        match k.len() {
            0 => 0.0,
            _ if frame <= k[0].frame => k[0].value,
            n if frame >= k[n - 1].frame => k[n - 1].value,
            _ => {
                let i = k.partition_point(|key| key.frame <= frame) - 1;
                segment(&k[i], &k[i + 1], frame)
            }
        }
    }
}

fn segment(a: &Key, b: &Key, frame: f64) -> f64 {
    match a.interpolation {
        Interpolation::Constant => a.value,
        Interpolation::Linear => a.value + (b.value - a.value) * (frame - a.frame) / (b.frame - a.frame),
        Interpolation::Bezier => {
            let p0 = [a.frame, a.value];
            let p3 = [b.frame, b.value];
            let (p1, p2) = correct_bezpart(p0, a.right, b.left, p3);
            let s = solve_x(p0[0], p1[0], p2[0], p3[0], frame);
            cubic(p0[1], p1[1], p2[1], p3[1], s)
        }
    }
}

/// Blender's `BKE_fcurve_correct_bezpart`: handles reaching past the
/// other key in frame are scaled back (both coordinates, keeping their
/// direction) so that the handles' frame extents fit between the keys.
fn correct_bezpart(p0: [f64; 2], p1: [f64; 2], p2: [f64; 2], p3: [f64; 2]) -> ([f64; 2], [f64; 2]) {
    let h1 = [p0[0] - p1[0], p0[1] - p1[1]];
    let h2 = [p3[0] - p2[0], p3[1] - p2[1]];
    let len = p3[0] - p0[0];
    let (len1, len2) = (h1[0].abs(), h2[0].abs());
    if len1 + len2 == 0.0 || len1 + len2 <= len {
        return (p1, p2);
    }
    let f = len / (len1 + len2);
    ([p0[0] - f * h1[0], p0[1] - f * h1[1]], [p3[0] - f * h2[0], p3[1] - f * h2[1]])
}

fn cubic(a: f64, b: f64, c: f64, d: f64, s: f64) -> f64 {
    let t = 1.0 - s;
    t * t * t * a + 3.0 * t * t * s * b + 3.0 * t * s * s * c + s * s * s * d
}

/// The parameter at which the (monotonic, after correction) frame cubic
/// reaches `x`. Bisection to 1e-12 rather than Blender's closed-form root
/// finder: the same root, with no case analysis (the curve is monotonic, so
/// the root is unique).
fn solve_x(x0: f64, x1: f64, x2: f64, x3: f64, x: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if cubic(x0, x1, x2, x3, mid) < x {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-13 {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// A channel of one bone: `location`, `rotation_euler` or `scale`, one curve per component.
pub type Channel = [FCurve; 3];

/// An MPFB2 animation: per bone, per channel name, its three curves.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Animation {
    pub bones: BTreeMap<String, BTreeMap<String, Channel>>,
    /// The first and last key frames of all curves.
    pub range: (f64, f64),
    /// The `metadata` object (`rig`, `leg_length`, `arm_length`).
    pub metadata: serde_json::Map<String, serde_json::Value>,
}

fn point(v: Option<&serde_json::Value>) -> Option<[f64; 2]> {
    let a = v?.as_array()?;
    (a.len() == 2).then_some([a[0].as_f64()?, a[1].as_f64()?])
}

impl Animation {
    /// Reads an MPFB2 animation file; an error is one line naming the file, bone and frame.
    pub fn read(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::parse(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Parses animation JSON.
    pub fn parse(text: &str) -> Result<Self, String> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        let data = v.get("animation_data").and_then(|d| d.as_object()).ok_or("no \"animation_data\" object")?;
        let mut bones: BTreeMap<String, BTreeMap<String, Channel>> = BTreeMap::new();
        let (mut first, mut last) = (f64::INFINITY, f64::NEG_INFINITY);
        for (bone, frames) in data {
            let frames = frames.as_object().ok_or_else(|| format!("bone {bone}: not an object of frames"))?;
            for (f, channels) in frames {
                let at = |e: &str| format!("bone {bone}, frame {f}: {e}");
                let frame: f64 = f.parse().map_err(|_| at("the frame is not a number"))?;
                let channels = channels.as_object().ok_or_else(|| at("not an object of channels"))?;
                for (name, ch) in channels {
                    let values = ch.get("values").and_then(|v| v.as_array()).ok_or_else(|| at(&format!("{name} has no values")))?;
                    let meta = ch.get("metadata").and_then(|v| v.as_array()).ok_or_else(|| at(&format!("{name} has no metadata")))?;
                    if values.len() != 3 || meta.len() != 3 {
                        return Err(at(&format!("{name} needs three values and three metadata")));
                    }
                    let curves = bones.entry(bone.clone()).or_default().entry(name.clone()).or_default();
                    for k in 0..3 {
                        let value = values[k].as_f64().ok_or_else(|| at(&format!("{name}[{k}] is not a number")))?;
                        let m = &meta[k];
                        let interpolation = match m.get("interpolation").and_then(|i| i.as_str()) {
                            Some("BEZIER") => Interpolation::Bezier,
                            Some("LINEAR") => Interpolation::Linear,
                            Some("CONSTANT") => Interpolation::Constant,
                            other => return Err(at(&format!("{name}[{k}]: interpolation {other:?} is not BEZIER, LINEAR or CONSTANT"))),
                        };
                        let left = point(m.get("handle_left")).ok_or_else(|| at(&format!("{name}[{k}]: handle_left is not [frame, value]")))?;
                        let right = point(m.get("handle_right")).ok_or_else(|| at(&format!("{name}[{k}]: handle_right is not [frame, value]")))?;
                        curves[k].keys.push(Key { frame, value, left, right, interpolation });
                    }
                    first = first.min(frame);
                    last = last.max(frame);
                }
            }
        }
        for channels in bones.values_mut() {
            for curves in channels.values_mut() {
                for c in curves.iter_mut() {
                    c.keys.sort_by(|a, b| a.frame.total_cmp(&b.frame));
                }
            }
        }
        if bones.is_empty() {
            return Err("no animated bone".into());
        }
        let metadata = v.get("metadata").and_then(|m| m.as_object()).cloned().unwrap_or_default();
        Ok(Self { bones, range: (first, last), metadata })
    }

    /// A channel's three values at `frame`, or `None` when the bone has no such channel.
    pub fn sample(&self, bone: &str, channel: &str, frame: f64) -> Option<[f64; 3]> {
        let c = self.bones.get(bone)?.get(channel)?;
        Some([c[0].eval(frame), c[1].eval(frame), c[2].eval(frame)])
    }

    /// A number of the metadata (`leg_length`, `arm_length`).
    pub fn meta_f64(&self, key: &str) -> Option<f64> {
        self.metadata.get(key).and_then(|v| v.as_f64())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(frame: f64, value: f64, left: [f64; 2], right: [f64; 2]) -> Key {
        Key { frame, value, left, right, interpolation: Interpolation::Bezier }
    }

    #[test]
    fn bezier_keys_are_interpolated_as_blender_at_chosen_frames() {
        // Flat handles a third of the way (AUTO_CLAMPED at extremes): 0 at frame 0, 1 at frame 3.
        let c = FCurve { keys: vec![key(0.0, 0.0, [-1.0, 0.0], [1.0, 0.0]), key(3.0, 1.0, [2.0, 1.0], [4.0, 1.0])] };
        // The frame cubic is then linear in s (0, 1, 2, 3), so s = frame / 3 and the
        // value is the smoothstep 3s² - 2s³: by hand at frames 1, 1.5 and 2.
        for (f, want) in [(0.0, 0.0), (1.0, 7.0 / 27.0), (1.5, 0.5), (2.0, 20.0 / 27.0), (3.0, 1.0)] {
            assert!((c.eval(f) - want).abs() < 1e-9, "frame {f}: {} vs {want}", c.eval(f));
        }
        // Constant outside the keys.
        assert_eq!((c.eval(-5.0), c.eval(9.0)), (0.0, 1.0));
        // Handles that are not a third apart: frames 0, 2, 2, 3, so x(s) = 6s - 6s² + 3s³
        // (monotonic); by hand at s = 0.5: x = 0.375*2 + 0.375*2 + 0.125*3 = 1.875 and
        // y = 0.375*0.5 + 0.375*1 + 0.125*1 = 0.6875.
        let c = FCurve { keys: vec![key(0.0, 0.0, [-1.0, 0.0], [2.0, 0.5]), key(3.0, 1.0, [2.0, 1.0], [4.0, 1.0])] };
        assert!((c.eval(1.875) - 0.6875).abs() < 1e-9, "{}", c.eval(1.875));
        // Handles reaching past each other are scaled back (Blender's correct_bezpart): a right
        // handle 3 frames out and a left one 2 frames back over a 2-frame gap: factor 2/5.
        let c = FCurve { keys: vec![key(0.0, 0.0, [-1.0, 0.0], [3.0, 3.0]), key(2.0, 1.0, [0.0, -1.0], [3.0, 1.0])] };
        let (p1, p2) = correct_bezpart([0.0, 0.0], [3.0, 3.0], [0.0, -1.0], [2.0, 1.0]);
        assert!((p1[0] - 1.2).abs() < 1e-12 && (p1[1] - 1.2).abs() < 1e-12 && (p2[0] - 1.2).abs() < 1e-12 && (p2[1] - 0.2).abs() < 1e-12, "{p1:?} {p2:?}");
        let mut prev = f64::NEG_INFINITY;
        for i in 0..=40 {
            let f = i as f64 * 0.05;
            let s = solve_x(0.0, 1.2, 1.2, 2.0, f);
            assert!(s >= prev && (cubic(0.0, 1.2, 1.2, 2.0, s) - f).abs() < 1e-9, "the corrected curve is a function of the frame");
            prev = s;
        }
        // At s = 0.5: frame 0.375*1.2*2 + 0.125*2 = 1.15, value 0.375*1.2 + 0.375*0.2 + 0.125 = 0.65.
        assert!((c.eval(1.15) - 0.65).abs() < 1e-9, "{}", c.eval(1.15));
        // Linear and constant keys.
        let lin = FCurve { keys: vec![Key { interpolation: Interpolation::Linear, ..key(0.0, 0.0, [0.0; 2], [0.0; 2]) }, key(4.0, 2.0, [0.0; 2], [0.0; 2])] };
        assert_eq!(lin.eval(1.0), 0.5);
        let con = FCurve { keys: vec![Key { interpolation: Interpolation::Constant, ..key(0.0, 3.0, [0.0; 2], [0.0; 2]) }, key(4.0, 2.0, [0.0; 2], [0.0; 2])] };
        assert_eq!(con.eval(3.9), 3.0);
    }

    #[test]
    fn an_mpfb_animation_is_read_per_bone_channel_and_component() {
        let m = r#"{"handle_left": [-1, 0], "handle_right": [1, 0], "interpolation": "BEZIER", "handle_left_type": "AUTO_CLAMPED", "handle_right_type": "AUTO_CLAMPED"}"#;
        let m3 = |f: f64, v: f64| format!(r#"{{"handle_left": [{}, {v}], "handle_right": [{}, {v}], "interpolation": "BEZIER"}}"#, f - 1.0, f + 1.0);
        let text = format!(
            r#"{{"animation_data": {{"root": {{"3": {{"location": {{"values": [1, 2, 3], "metadata": [{a}, {b}, {c}]}}}}, "0": {{"location": {{"values": [0, 0, 0], "metadata": [{m}, {m}, {m}]}}}}}}}},
                "metadata": {{"rig": "default_no_toes", "leg_length": 0.75}}}}"#,
            a = m3(3.0, 1.0),
            b = m3(3.0, 2.0),
            c = m3(3.0, 3.0)
        );
        let a = Animation::parse(&text).unwrap();
        assert_eq!(a.range, (0.0, 3.0));
        assert_eq!(a.meta_f64("leg_length"), Some(0.75));
        let v = a.sample("root", "location", 1.5).unwrap();
        assert!((v[0] - 0.5).abs() < 1e-9 && (v[1] - 1.0).abs() < 1e-9 && (v[2] - 1.5).abs() < 1e-9, "{v:?}: keys in frame order, the midpoint");
        assert_eq!(a.sample("root", "rotation_euler", 1.0), None);
        for (bad, want) in [
            (r#"{"animation_data": {"root": {"x": {}}}}"#.to_string(), "bone root, frame x: the frame is not a number"),
            (r#"{"animation_data": {}}"#.to_string(), "no animated bone"),
            (text.replace("\"BEZIER\"", "\"ELASTIC\""), "interpolation Some(\"ELASTIC\")"),
            (text.replace("[1, 2, 3]", "[1, 2]"), "three values"),
        ] {
            let e = Animation::parse(&bad).unwrap_err();
            assert!(e.contains(want), "{e}");
        }
    }
}
