//! The MakeHuman people rendered (`#[ignore]`d: they need the anny wheel,
//! fetched with pip; CI runs them): a person's annotation box is the
//! projection of its mesh's extremes and holds its pixels, tightly when
//! nothing hides it; the foot point lies between the feet on the ground;
//! the output does not depend on the number of threads.

use mvassoc_geometry::{ImageSize, WorldPoint};
use mvassoc_synth::dataset::Bodies;
use mvassoc_synth::render::actors_at;
use mvassoc_synth::{render_frame, SynthConfig};
use std::path::Path;

fn config(frames: usize, people: usize, size: ImageSize, cameras: &[usize]) -> SynthConfig {
    SynthConfig { people, seed: 11, size, cameras: cameras.to_vec(), bodies: Bodies::Human, ..SynthConfig::new(Path::new("unused"), frames) }
}

#[test]
#[ignore = "needs the anny wheel (fetched with pip); CI runs it"]
fn a_persons_box_is_the_projection_of_its_mesh_and_holds_its_pixels() {
    let size = ImageSize::new(640, 360);
    let cfg = config(2, 12, size, &[0, 3, 5]);
    let scene = cfg.scene().unwrap_or_else(|e| panic!("{e}"));
    let cams = cfg.cameras_at_size();
    let (mut checked, mut tight) = (0, 0);
    for k in 0..2 {
        let fr = render_frame(&cfg, &scene, &cams, k, true);
        let actors = actors_at(&scene, k);
        for (c, view) in &fr.views {
            let ids = view.person_ids.as_ref().unwrap();
            for p in &fr.persons {
                let i = p.person_id as usize;
                let mesh = actors[i].mesh.as_ref().expect("a human scene");
                // The foot point: on the ground, between the ankles, near the body's axis.
                assert_eq!(mesh.foot.z, 0.0);
                assert!((mesh.foot.x - actors[i].cx).hypot(mesh.foot.y - actors[i].cy) < 30.0, "person {i}'s feet are under the body");
                let Some(b) = p.boxes[*c] else { continue };
                // By hand: the extremes of every drawn vertex's projection.
                let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
                for v in mesh.drawn_vertices() {
                    let q = cams[*c].project(&WorldPoint::from(*v)).unwrap();
                    (x0, y0, x1, y1) = (x0.min(q.x), y0.min(q.y), x1.max(q.x), y1.max(q.y));
                }
                assert!((b.xmin - x0).abs() < 1e-9 && (b.ymin - y0).abs() < 1e-9 && (b.xmax - x1).abs() < 1e-9 && (b.ymax - y1).abs() < 1e-9, "C{} person {i}", c + 1);
                // Its pixels lie in the box (a pixel is owned when half its samples show the person).
                let (mut px0, mut py0, mut px1, mut py1, mut n) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN, 0);
                for (idx, &id) in ids.iter().enumerate() {
                    if id == i as i32 {
                        let (x, y) = ((idx % size.width as usize) as f64, (idx / size.width as usize) as f64);
                        assert!(x >= b.xmin - 1.0 && x <= b.xmax + 1.0 && y >= b.ymin - 1.0 && y <= b.ymax + 1.0, "C{} person {i}: pixel ({x}, {y}) outside {b:?}", c + 1);
                        (px0, py0, px1, py1, n) = (px0.min(x), py0.min(y), px1.max(x), py1.max(y), n + 1);
                    }
                }
                assert!(n > 0, "a box only for a visible person");
                checked += 1;
                // Nothing in front and inside the image: the pixels reach the box's edges.
                let inside = b.xmin >= 0.0 && b.ymin >= 0.0 && b.xmax < size.width as f64 && b.ymax < size.height as f64;
                if view.visible_pixels[i] == view.unoccluded_pixels[i] && inside && b.height() > 40.0 {
                    tight += 1;
                    for (got, want) in [(px0, b.xmin), (py0, b.ymin), (px1, b.xmax), (py1, b.ymax)] {
                        assert!((got - want).abs() <= 2.0, "C{} person {i}: pixels span ({px0}, {py0})-({px1}, {py1}), box {b:?}", c + 1);
                    }
                }
            }
            // Visible people have pixels and their counts are consistent.
            for (i, (&vis, &unocc)) in view.visible_pixels.iter().zip(&view.unoccluded_pixels).enumerate() {
                assert!(vis <= unocc + unocc / 50 + 2, "C{} person {i}: {vis} visible of {unocc}", c + 1);
                assert_eq!(vis as usize, ids.iter().filter(|&&id| id == i as i32).count());
            }
        }
    }
    assert!(checked >= 20 && tight >= 5, "checked {checked} boxes, {tight} of them unoccluded");
}

#[test]
#[ignore = "needs the anny wheel (fetched with pip); CI runs it"]
fn human_output_does_not_depend_on_the_number_of_threads() {
    let cfg = config(2, 8, ImageSize::new(320, 180), &[0, 5]);
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
    let (sa, sb) = (one.install(|| cfg.scene().unwrap()), three.install(|| cfg.scene().unwrap()));
    assert_eq!(sa, sb, "the same people");
    let cams = cfg.cameras_at_size();
    let a = one.install(|| render_frame(&cfg, &sa, &cams, 1, true));
    let b = three.install(|| render_frame(&cfg, &sb, &cams, 1, true));
    assert_eq!(a.persons, b.persons);
    for ((ca, va), (cb, vb)) in a.views.iter().zip(&b.views) {
        assert_eq!(ca, cb);
        assert_eq!(va.rgb.as_raw(), vb.rgb.as_raw());
        assert_eq!(va.person_ids, vb.person_ids);
        assert_eq!(va.visible_pixels, vb.visible_pixels);
        assert_eq!(va.unoccluded_pixels, vb.unoccluded_pixels);
    }
    // A different seed draws different people.
    let other = SynthConfig { seed: 12, ..cfg.clone() }.scene().unwrap();
    assert_ne!(other, sa);
}

#[test]
#[ignore = "needs the anny wheel (fetched with pip); CI runs it"]
fn skipping_the_skins_back_faces_changes_nothing_visible() {
    let cfg = config(1, 10, ImageSize::new(480, 270), &[0, 4]);
    let scene = cfg.scene().unwrap();
    let cams = cfg.cameras_at_size();
    let mut all_faces = scene.clone();
    let mut cast = (**scene.humans.as_ref().unwrap()).clone();
    for b in &mut cast.bodies {
        let mut body = (**b).clone();
        body.closed = 0;
        *b = std::sync::Arc::new(body);
    }
    all_faces.humans = Some(std::sync::Arc::new(cast));
    let (a, b) = (render_frame(&cfg, &scene, &cams, 0, true), render_frame(&cfg, &all_faces, &cams, 0, true));
    for ((_, va), (_, vb)) in a.views.iter().zip(&b.views) {
        let (ia, ib) = (va.person_ids.as_ref().unwrap(), vb.person_ids.as_ref().unwrap());
        let differ = ia.iter().zip(ib).filter(|(x, y)| x != y).count();
        let people = ib.iter().filter(|&&i| i >= 0).count();
        assert!(people > 1000 && differ * 500 <= people, "{differ} of {people} person pixels change");
        let px = va.rgb.as_raw().chunks(3).zip(vb.rgb.as_raw().chunks(3)).filter(|(x, y)| x != y).count();
        assert!(px * 200 <= people, "{px} pixels change colour");
    }
}
