//! Figures of the all-camera association: a bird's-eye map of the ground
//! with the cameras, their fields of view on the ground and every identity's
//! track, and a mosaic of one frame's views with boxes coloured and labelled
//! by global id.

use crate::figures::{register_font, thick_rect, PALETTE};
use anyhow::{anyhow, Result};
use image::{Rgb, RgbImage};
use mvassoc_datasets::identities::{IdentityFrame, Identities};
use mvassoc_datasets::{CameraIndex, Dataset};
use mvassoc_geometry::PixelBox;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;

fn colour(id: u64) -> [u8; 3] {
    PALETTE[(id as usize).wrapping_mul(7) % PALETTE.len()]
}

/// The bird's-eye map: ground grid, cameras (dot and number), their fields
/// of view on the ground (outlines), and each identity's track (a polyline of
/// its fused ground positions, in its colour, labelled with its id).
pub fn map(path: &Path, ds: &Dataset, cameras: &[CameraIndex], ids: &Identities) -> Result<()> {
    register_font();
    let (gx0, gx1, gy0, gy1) = ds.description.grid_extent();
    let (sx, sy) = (gx1 - gx0, gy1 - gy0);
    let margin = 0.35 * sx.max(sy);
    let centres: Vec<_> = cameras.iter().map(|c| ds.cameras[c.0].centre()).collect();
    let x0 = centres.iter().map(|c| c.x).fold(gx0 - 0.1 * sx, f64::min).max(gx0 - margin);
    let x1 = centres.iter().map(|c| c.x).fold(gx1 + 0.1 * sx, f64::max).min(gx1 + margin);
    let y0 = centres.iter().map(|c| c.y).fold(gy0 - 0.1 * sy, f64::min).max(gy0 - margin);
    let y1 = centres.iter().map(|c| c.y).fold(gy1 + 0.1 * sy, f64::max).min(gy1 + margin);
    let w = 900u32;
    let h = ((w as f64) * (y1 - y0) / (x1 - x0)).clamp(300.0, 1400.0) as u32;
    let mut tracks: BTreeMap<u64, Vec<(f64, f64)>> = BTreeMap::new();
    for f in &ids.frames {
        for p in &f.people {
            if let Some([x, y]) = p.ground {
                tracks.entry(p.id).or_default().push((x, y));
            }
        }
    }
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{} identities over {} frames ({})", tracks.len(), ids.frames.len(), ids.method), ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("{e}"))?;
        let unit = ds.description.unit_name();
        chart
            .configure_mesh()
            .x_desc(format!("X ({unit})"))
            .y_desc(format!("Y ({unit})"))
            .light_line_style(WHITE)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .draw_series(std::iter::once(Rectangle::new([(gx0, gy0), (gx1, gy1)], RGBColor(235, 235, 235).filled())))
            .map_err(|e| anyhow!("{e}"))?;
        let far = 1.5 * sx.max(sy);
        for (k, c) in cameras.iter().enumerate() {
            let mut fp = ds.cameras[c.0].ground_footprint(far);
            fp.push(fp[0]);
            let col = RGBColor(90, 90, 200).mix(0.6);
            chart.draw_series(std::iter::once(PathElement::new(fp, col.stroke_width(1)))).map_err(|e| anyhow!("{e}"))?;
            let p = (centres[k].x, centres[k].y);
            chart.draw_series(std::iter::once(Circle::new(p, 5, BLUE.filled()))).map_err(|e| anyhow!("{e}"))?;
            chart
                .draw_series(std::iter::once(Text::new(c.to_string(), p, ("sans-serif", 16).into_font().color(&BLUE))))
                .map_err(|e| anyhow!("{e}"))?;
        }
        for (id, pts) in &tracks {
            let [r, g, b] = colour(*id);
            let col = RGBColor(r, g, b);
            chart.draw_series(std::iter::once(PathElement::new(pts.clone(), col.stroke_width(2)))).map_err(|e| anyhow!("{e}"))?;
            let last = *pts.last().expect("a track has a point");
            chart.draw_series(std::iter::once(Circle::new(last, 3, col.filled()))).map_err(|e| anyhow!("{e}"))?;
            chart
                .draw_series(std::iter::once(Text::new(id.to_string(), last, ("sans-serif", 11).into_font().color(&col))))
                .map_err(|e| anyhow!("{e}"))?;
        }
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    let img = RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow!("map buffer size"))?;
    crate::figures::save_png(path, &img)
}

/// One frame's views tiled (3 per row, each at 480 pixels wide), boxes
/// coloured by global id with the id written above each; views without
/// images (no Image_subsets) are drawn grey.
pub fn mosaic(ds: &Dataset, cameras: &[CameraIndex], frame: &IdentityFrame) -> Result<RgbImage> {
    register_font();
    let native = ds.description.native_size;
    let tw = 480u32;
    let th = (tw as f64 * native.height as f64 / native.width as f64).round() as u32;
    let cols = 3u32.min(cameras.len() as u32).max(1);
    let rows = (cameras.len() as u32).div_ceil(cols);
    let (w, h) = (cols * tw, rows * (th + 18));
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let scale = tw as f64 / native.width as f64;
    let mut labels: Vec<(i32, i32, String, [u8; 3])> = Vec::new();
    for (k, &c) in cameras.iter().enumerate() {
        let (ox, oy) = ((k as u32 % cols) * tw, (k as u32 / cols) * (th + 18) + 18);
        let view = if ds.has_images {
            let full = ds.load_image(c, mvassoc_datasets::FrameId(frame.frame))?;
            image::imageops::resize(&full, tw, th, image::imageops::FilterType::Triangle)
        } else {
            RgbImage::from_pixel(tw, th, Rgb([200, 200, 200]))
        };
        image::imageops::replace(&mut img, &view, ox as i64, oy as i64);
        labels.push((ox as i32 + 4, oy as i32 - 16, format!("{c}, frame {}", frame.frame), [0, 0, 0]));
        let key = c.one_based().to_string();
        for p in &frame.people {
            let Some(b) = p.boxes.get(&key) else { continue };
            let bx = PixelBox { xmin: b[0] * scale + ox as f64, ymin: b[1] * scale + oy as f64, xmax: b[2] * scale + ox as f64, ymax: b[3] * scale + oy as f64 };
            thick_rect(&mut img, &bx, Rgb(colour(p.id)), 0);
            labels.push((bx.xmin as i32, (bx.ymin as i32 - 13).max(oy as i32), p.id.to_string(), colour(p.id)));
        }
    }
    let mut buf = img.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        for (x, y, text, [r, g, b]) in labels {
            root.draw(&Text::new(text, (x, y), ("sans-serif", 13).into_font().color(&RGBColor(r, g, b))))
                .map_err(|e| anyhow!("{e}"))?;
        }
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow!("mosaic buffer size"))
}
