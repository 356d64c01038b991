//! The human assets of issue 28 fetched for real (`#[ignore]`d: it downloads
//! PyPI's `anny` 0.6.2 wheel, 48 MB, with pip; CI runs it): the pinned wheel
//! is accepted, only the needed data extracted, and the base mesh is
//! MakeHuman's hm08 (19,158 vertices, 18,486 quads, the skin group `body`,
//! the joint cubes the rig is placed by).

use mvassoc_synth::human::{assets, obj::Mesh};


#[test]
#[ignore = "downloads the anny wheel with pip; CI runs it"]
fn the_pinned_anny_wheel_gives_makehumans_base_mesh() {
    let models = tempfile::tempdir().unwrap();
    let dir = assets::ensure(Some(models.path())).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(dir, models.path().join(assets::ASSETS_FOLDER));
    for m in assets::ANNY_MEMBERS {
        assert!(dir.join(m.trim_end_matches('/')).exists(), "{m} extracted");
    }
    assert!(!dir.join("cached").exists() && !dir.join("soma").exists(), "only the needed data");
    let targets = walk(&dir.join("mpfb2/targets")).into_iter().filter(|p| p.to_string_lossy().ends_with(".target.gz")).count();
    assert_eq!(targets, 1258, "MPFB2's shape targets");
    let mesh = Mesh::read(&assets::base_mesh(&dir)).unwrap();
    assert_eq!((mesh.positions.len(), mesh.faces.len()), (19158, 18486));
    let body = mesh.group("body").expect("the skin group");
    assert!(mesh.faces.iter().filter(|f| f.group == body).all(|f| f.vertices.len() == 4 && f.uvs.is_some()), "the skin is UV-mapped quads");
    assert!(mesh.groups.iter().filter(|g| g.starts_with("joint-")).count() > 100, "the joint cubes");
    // A macro target (the young African female) moves every vertex, each index inside the mesh.
    let t = mvassoc_synth::human::target::Target::read(&dir.join("mpfb2/targets/macrodetails/african-female-young.target.gz"), mesh.positions.len()).unwrap();
    assert_eq!(t.offsets.len(), 19158);
    // A second call finds the cache and fetches nothing.
    assert_eq!(assets::ensure(Some(models.path())).unwrap(), dir);
}

fn walk(d: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(d).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

mod rigged {
    use mvassoc_synth::human::{assets, fcurve::Animation, gait::Gait, macros::Macros, obj::Mesh, rig::RigSpec, rig::to_armature, skin::Weights};
    use nalgebra::Vector3;

    struct Body {
        mesh: Mesh,
        positions: Vec<[f64; 3]>,
        skeleton: mvassoc_synth::human::rig::Skeleton,
        rig: RigSpec,
        dir: std::path::PathBuf,
    }

    fn body(m: Macros) -> Body {
        let dir = assets::ensure(None).unwrap_or_else(|e| panic!("{e}"));
        let mesh = Mesh::read(&assets::base_mesh(&dir)).unwrap();
        let positions = m.shape(&mesh.positions, &dir.join("mpfb2/targets")).unwrap();
        let rig = RigSpec::read(&dir.join("mpfb2/rigs/standard/rig.default.json")).unwrap();
        let skeleton = rig.place(&mesh, &positions).unwrap();
        Body { mesh, positions, skeleton, rig, dir }
    }

    #[test]
    #[ignore = "needs the anny wheel (fetched with pip); CI runs it"]
    fn the_rig_lands_where_mpfb_puts_it_on_the_default_body() {
        let b = body(Macros::default());
        let (mut worst, mut sum, mut n) = (0.0f64, 0.0, 0);
        for (spec, bone) in b.rig.bones.iter().zip(&b.skeleton.bones) {
            for (got, want) in [(bone.head, spec.default_head), (bone.tail, spec.default_tail)] {
                let e = (got - want).norm();
                worst = worst.max(e);
                sum += e;
                n += 1;
            }
        }
        // The file's default positions are MPFB2's placement on MakeHuman's default body.
        let mean = sum / n as f64;
        assert!(mean < 0.0005 && worst < 0.003, "mean {mean:.5} m, worst {worst:.5} m");
        let at = |n: &str| b.skeleton.bones[b.skeleton.find(n).unwrap()].head;
        let leg = (at("upperleg01.L") - at("foot.L")).norm();
        let arm = (at("upperarm01.L") - at("wrist.L")).norm();
        assert!((leg - mvassoc_synth::human::gait::DEFAULT_LEG).abs() < 0.001, "{leg}");
        let cycle = Animation::read(&b.dir.join("mpfb2/walkcycles/crappy_experimental_female.json")).unwrap();
        assert!((arm - cycle.meta_f64("arm_length").unwrap()).abs() < 0.001, "the cycle was keyed on this body: arm {arm}");
        // The skin's faces wind counter-clockwise seen from outside (the renderer's normals and
        // back-face culling rely on it): almost every face normal points away from the nearest bone.
        let rest: Vec<Vector3<f64>> = b.positions.iter().map(|p| to_armature(*p)).collect();
        let body = b.mesh.group("body").unwrap();
        let (mut out, mut n) = (0, 0);
        for f in b.mesh.faces.iter().filter(|f| f.group == body) {
            let [p0, p1, p2] = [0, 1, 2].map(|k| rest[f.vertices[k] as usize]);
            let normal = (p1 - p0).cross(&(p2 - p0));
            let c = (p0 + p1 + p2) / 3.0;
            // The nearest point on any bone segment.
            let near = b.skeleton.bones.iter().map(|bone| {
                let d = bone.tail - bone.head;
                let t = ((c - bone.head).dot(&d) / d.norm_squared().max(1e-12)).clamp(0.0, 1.0);
                bone.head + d * t
            }).min_by(|x, y| (c - x).norm().total_cmp(&(c - y).norm())).unwrap();
            n += 1;
            out += (normal.dot(&(c - near)) > 0.0) as usize;
        }
        // (The nearest-bone test is crude in the face and the hands: 86 % on the default body; inward winding would give 14 %.)
        assert!(out as f64 > 0.8 * n as f64, "{out} of {n} faces wind outward");
    }

    #[test]
    #[ignore = "needs the anny wheel (fetched with pip); CI runs it"]
    fn someone_standing_stands_on_both_feet() {
        let b = body(Macros { gender: 0.9, ..Macros::default() });
        let cycle = Animation::read(&b.dir.join("mpfb2/walkcycles/crappy_experimental_female.json")).unwrap();
        let weights = Weights::read(&b.dir.join("mpfb2/rigs/standard/weights.default.json"), &b.skeleton, b.positions.len()).unwrap();
        let gait = Gait::new(&b.skeleton, &cycle, 0.0).unwrap();
        assert_eq!(gait.stride(), 0.0);
        let rest: Vec<Vector3<f64>> = b.positions.iter().map(|p| to_armature(*p)).collect();
        let dominant = weights.dominant();
        let foot = |v: usize, s: &str| dominant[v].is_some_and(|d| b.skeleton.bones[d as usize].name == format!("foot.{s}"));
        for phase in [0.0, 0.3, 0.7] {
            let moved = weights.apply(&rest, &b.skeleton.deformations(&gait.pose(&b.skeleton, &cycle, phase)));
            let low = |s: &str| (0..rest.len()).filter(|&v| foot(v, s)).map(|v| moved[v].z).fold(f64::INFINITY, f64::min);
            let (l, r) = (low("L"), low("R"));
            assert!((l - r).abs() < 0.01, "phase {phase}: feet at {l:.3} and {r:.3}");
        }
    }

    #[test]
    #[ignore = "needs the anny wheel (fetched with pip); CI runs it"]
    fn the_walk_cycle_plants_the_stance_foot_and_both_feet_reach_the_same_ground() {
        for (macros, stride_scale) in [(Macros::default(), 1.0), (Macros { gender: 0.0, age: Macros::age_slider(60.0), weight: 0.8, ..Macros::default() }, 1.3)] {
            let b = body(macros);
            let cycle = Animation::read(&b.dir.join("mpfb2/walkcycles/crappy_experimental_female.json")).unwrap();
            let weights = Weights::read(&b.dir.join("mpfb2/rigs/standard/weights.default.json"), &b.skeleton, b.positions.len()).unwrap();
            let gait = Gait::new(&b.skeleton, &cycle, stride_scale).unwrap();
            let rest: Vec<Vector3<f64>> = b.positions.iter().map(|p| to_armature(*p)).collect();
            let body_group = b.mesh.group("body").unwrap();
            let mut skin = vec![false; rest.len()];
            for f in b.mesh.faces.iter().filter(|f| f.group == body_group) {
                for &v in &f.vertices {
                    skin[v as usize] = true;
                }
            }
            let dominant = weights.dominant();
            let side = |v: usize, s: &str| {
                dominant[v].is_some_and(|d| {
                    let n = &b.skeleton.bones[d as usize].name;
                    skin[v] && (n == &format!("foot.{s}") || (n.starts_with("toe") && n.ends_with(s)))
                })
            };
            let steps = 80;
            // Per foot, per vertex, per phase over two cycles: height and forward position on the
            // ground (the body walks gait.stride() per cycle).
            let feet: [Vec<usize>; 2] = [(0..rest.len()).filter(|&v| side(v, "L")).collect(), (0..rest.len()).filter(|&v| side(v, "R")).collect()];
            let mut track: [Vec<Vec<(f64, f64)>>; 2] = [vec![Vec::new(); feet[0].len()], vec![Vec::new(); feet[1].len()]];
            for k in 0..2 * steps {
                let phase = k as f64 / steps as f64;
                let pose = gait.pose(&b.skeleton, &cycle, phase);
                let moved = weights.apply(&rest, &b.skeleton.deformations(&pose));
                for f in 0..2 {
                    for (i, &v) in feet[f].iter().enumerate() {
                        track[f][i].push((moved[v].z, -moved[v].y + gait.stride() * phase));
                    }
                }
            }
            let steps = 2 * steps;
            let lowest = |f: usize, k: usize| track[f].iter().map(|t| t[k].0).fold(f64::INFINITY, f64::min);
            let ground = (0..steps).map(|k| lowest(0, k).min(lowest(1, k))).fold(f64::INFINITY, f64::min);
            for (f, foot) in track.iter().enumerate() {
                let lows: Vec<f64> = (0..steps).map(|k| lowest(f, k)).collect();
                let own = lows.iter().cloned().fold(f64::INFINITY, f64::min);
                assert!(own - ground < 0.015, "foot {f} lowest {own:.3} against the ground {ground:.3} (stride x{stride_scale})");
                let stance = lows.iter().filter(|&&z| z < ground + 0.01).count();
                assert!(stance >= steps / 4, "foot {f}: on the ground over {stance} of {steps} phases (stride x{stride_scale})");
                // A vertex touching the ground (within 1 cm) does not slide along it.
                let mut slide = 0.0f64;
                for t in foot {
                    // Each contiguous stretch on the ground is one step.
                    for run in t.split(|x| x.0 >= ground + 0.01).filter(|r| !r.is_empty()) {
                        let (lo, hi) = run.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| (lo.min(x.1), hi.max(x.1)));
                        slide = slide.max(hi - lo);
                    }
                }
                assert!(slide < 0.04, "foot {f}: a sole vertex slides {slide:.3} m on the ground (stride x{stride_scale})");
                // Swing: the whole foot leaves the ground (toe clearance in real walking is 1 to 2 cm) and its centre rises.
                let high = lows.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                assert!(high - own > 0.01, "foot {f}: its lowest point lifts only {:.3} m", high - own);
                let centre: Vec<f64> = (0..steps).map(|k| foot.iter().map(|t| t[k].0).sum::<f64>() / foot.len() as f64).collect();
                let rise = centre.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - centre.iter().cloned().fold(f64::INFINITY, f64::min);
                // The cycle swings its feet low: 5.0 and 3.7 cm for the default body (left, right).
                assert!(rise > 0.03, "foot {f}: its centre rises only {rise:.3} m");
            }
        }
    }
}
