//! A contact sheet of the walk cycle on one MakeHuman body: eight phases
//! seen from the side and four from the front, the skin's vertices splatted
//! with a depth test (a look at the rig, the skinning and the cycle before
//! the renderer draws them). `cargo run --release -p mvassoc-synth --example
//! walk_sheet -- OUT.png [STRIDE_SCALE] [GENDER]`; the assets come from the
//! model cache (fetched when absent).

use mvassoc_synth::human::{assets, fcurve::Animation, gait::Gait, macros::Macros, obj::Mesh, rig::to_armature, rig::RigSpec, skin::Weights};
use nalgebra::Vector3;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).ok_or("usage: walk_sheet OUT.png [STRIDE_SCALE] [GENDER]")?;
    let stride_scale: f64 = args.get(2).map(|s| s.parse().map_err(|_| format!("'{s}' is not a number"))).transpose()?.unwrap_or(1.0);
    let gender: f64 = args.get(3).map(|s| s.parse().map_err(|_| format!("'{s}' is not a number"))).transpose()?.unwrap_or(0.5);
    let dir = assets::ensure(None)?;
    let mesh = Mesh::read(&assets::base_mesh(&dir))?;
    let positions = Macros { gender, ..Macros::default() }.shape(&mesh.positions, &dir.join("mpfb2/targets"))?;
    let skeleton = RigSpec::read(&dir.join("mpfb2/rigs/standard/rig.default.json"))?.place(&mesh, &positions)?;
    let weights = Weights::read(&dir.join("mpfb2/rigs/standard/weights.default.json"), &skeleton, positions.len())?;
    let cycle = Animation::read(&dir.join("mpfb2/walkcycles/crappy_experimental_female.json"))?;
    let gait = Gait::new(&skeleton, &cycle, stride_scale)?;
    let body = mesh.group("body").ok_or("no body group")?;
    let mut skin = vec![false; positions.len()];
    for f in mesh.faces.iter().filter(|f| f.group == body) {
        for &v in &f.vertices {
            skin[v as usize] = true;
        }
    }
    let rest: Vec<Vector3<f64>> = positions.iter().map(|p| to_armature(*p)).collect();
    let (cell, scale) = (220u32, 100.0); // pixels per cell, pixels per metre
    let mut img = image::RgbImage::from_pixel(cell * 8, cell * 2, image::Rgb([255, 255, 255]));
    for k in 0..12 {
        let (side, phase, col, row) = if k < 8 { (true, k as f64 / 8.0, k, 0) } else { (false, (k - 8) as f64 / 4.0, (k - 8) * 2, 1) };
        let moved = weights.apply(&rest, &skeleton.deformations(&gait.pose(&skeleton, &cycle, phase)));
        let mut depth = vec![f64::INFINITY; (cell * cell) as usize];
        for (v, p) in moved.iter().enumerate().filter(|(v, _)| skin[*v]) {
            // Side: forward (-Y) to the right, seen from +X; front: X to the left, seen from -Y.
            let (u, d) = if side { (-p.y, -p.x) } else { (-p.x, p.y) };
            let (x, y) = ((cell as f64 / 2.0 + u * scale) as i64, (cell as f64 * 0.45 - p.z * scale * 1.0) as i64);
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (x, y) = (x + dx, y + dy);
                if x < 0 || y < 0 || x >= cell as i64 || y >= cell as i64 {
                    continue;
                }
                let i = (y as u32 * cell + x as u32) as usize;
                if d < depth[i] {
                    depth[i] = d;
                    let shade = (140.0 + 400.0 * d).clamp(30.0, 230.0) as u8;
                    let c = if v % 2 == 0 { shade } else { shade.saturating_sub(10) };
                    img.put_pixel(col * cell + x as u32, row * cell + y as u32, image::Rgb([c, c / 2 + 40, c / 3 + 30]));
                }
            }
        }
        // The ground line.
        let gy = (cell as f64 * 0.45 + 0.818 * scale) as u32;
        for x in 0..cell {
            img.put_pixel(col * cell + x, row * cell + gy.min(cell - 1), image::Rgb([0, 0, 0]));
        }
    }
    img.save(out).map_err(|e| format!("{out}: {e}"))?;
    println!("{out}: stride {:.3} m per cycle", gait.stride());
    Ok(())
}
