//! Renders one frame of the default scene and writes a montage of the
//! seven views (the README picture): `montage OUT.jpg [WIDTH] [SEED] [FRAME]`;
//! with `MVASSOC_MONTAGE_BOXES` set, the person boxes are drawn too; with
//! `MVASSOC_MONTAGE_BODIES=human`, the people are MakeHuman bodies.

use mvassoc_geometry::ImageSize;
use mvassoc_synth::{render_frame, SynthConfig};

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).map(String::as_str).unwrap_or("synth-frame.jpg");
    let tile_w: u32 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(640);
    let seed: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0);
    let k: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(0);
    let tile_h = tile_w * 9 / 16;
    let mut cfg = SynthConfig::new("unused", k + 1);
    cfg.seed = seed;
    cfg.size = ImageSize::new(tile_w, tile_h);
    if std::env::var("MVASSOC_MONTAGE_BODIES").is_ok_and(|v| v == "human") {
        cfg.bodies = mvassoc_synth::dataset::Bodies::Human;
    }
    let scene = cfg.scene().map_err(|e| e.to_string())?;
    let cams = cfg.cameras_at_size();
    let t = std::time::Instant::now();
    let fr = render_frame(&cfg, &scene, &cams, k, false);
    eprintln!("rendered 7 views at {} in {:.2} s", cfg.size, t.elapsed().as_secs_f64());
    if out == "none" {
        return Ok(());
    }
    // 4 x 2 tiles: C1..C7 and an overview from a virtual camera high above.
    let mut m = image::RgbImage::new(tile_w * 4, tile_h * 2);
    let f = tile_w as f64 * 0.9;
    let k_over = nalgebra::Matrix3::new(f, 0.0, tile_w as f64 / 2.0, 0.0, f, tile_h as f64 / 2.0, 0.0, 0.0, 1.0);
    let over = mvassoc_geometry::Camera::look_at(
        k_over,
        mvassoc_geometry::WorldPoint::new(-2600.0, 900.0, 3200.0),
        mvassoc_geometry::WorldPoint::new(300.0, 900.0, 0.0),
        cfg.size,
    )
    .unwrap();
    let actors = mvassoc_synth::render::actors_at(&scene, k);
    let ov = mvassoc_synth::render::render_view(&scene.set, &actors, &over, &mvassoc_synth::Photometry::for_camera(seed, 0), 0, false);
    image::imageops::replace(&mut m, &ov.rgb, (3 * tile_w) as i64, tile_h as i64);
    for (c, v) in &fr.views {
        let (tx, ty) = ((*c as u32 % 4) * tile_w, (*c as u32 / 4) * tile_h);
        image::imageops::replace(&mut m, &v.rgb, tx as i64, ty as i64);
    }
    for b in &fr.persons {
        for (c, bx) in b.boxes.iter().enumerate() {
            if let (Some(bx), true) = (bx, std::env::var_os("MVASSOC_MONTAGE_BOXES").is_some()) {
                let (tx, ty) = ((c as u32 % 4) * tile_w, (c as u32 / 4) * tile_h);
                let put = |m: &mut image::RgbImage, x: f64, y: f64| {
                    let (x, y) = (x.round() as i64, y.round() as i64);
                    if x >= 0 && y >= 0 && x < tile_w as i64 && y < tile_h as i64 {
                        m.put_pixel(tx + x as u32, ty + y as u32, image::Rgb([0, 255, 0]));
                    }
                };
                for x in bx.xmin as i64..=bx.xmax as i64 {
                    put(&mut m, x as f64, bx.ymin);
                    put(&mut m, x as f64, bx.ymax);
                }
                for y in bx.ymin as i64..=bx.ymax as i64 {
                    put(&mut m, bx.xmin, y as f64);
                    put(&mut m, bx.xmax, y as f64);
                }
            }
        }
    }
    if out == "none" {
        return Ok(());
    }
    if out.ends_with(".png") {
        m.save(out).expect("write montage");
    } else {
        let f = std::fs::File::create(out).expect("create montage");
        let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(std::io::BufWriter::new(f), 75);
        enc.encode_image(&m).expect("write montage");
    }
    Ok(())
}
