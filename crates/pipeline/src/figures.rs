//! Pictures a person would rather look at than read: F1 heatmaps over
//! theta x sigma (plotters), association figures (two views side by side,
//! boxes coloured by predicted identity, green/red links), and the
//! homography warp of view a blended over view b (the paper's Figures 3-6).

use crate::sweep::{GridRow, SIGMAS, THETAS};
use anyhow::{anyhow, Result};
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_hollow_rect_mut, draw_line_segment_mut};
use imageproc::rect::Rect;
use mvassoc_assoc::eval::PairFrame;
use mvassoc_geometry::{Homography, Pixel};
use mvassoc_correspondence::Mask;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

static FONT: Once = Once::new();

/// plotters draws text with ab_glyph from a registered font; DejaVu Sans is
/// embedded (the `dejavu` crate) so figures need no system fonts.
pub(crate) fn register_font() {
    FONT.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Encodes an RGB image as PNG and writes it atomically.
pub fn save_png(path: &Path, img: &RgbImage) -> Result<()> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
    if let Some(d) = path.parent() {
        mvassoc_datasets::io::create_dir_all(d)?;
    }
    mvassoc_datasets::io::write_atomic(path, &bytes)?;
    Ok(())
}

/// A heatmap of F1 over theta (rows) x sigma (columns) for one pair and
/// metric, with the value in each cell and the best cell outlined.
pub fn f1_heatmap(path: &Path, title: &str, rows: &[&GridRow]) -> Result<()> {
    register_font();
    let (w, h) = (720u32, 444u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let whole = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        whole.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let (root, legend) = whole.split_vertically(420);
        legend
            .draw(&Text::new(
                "cell: F1 % (colour from dark blue, 0, to yellow, 100); red outline: the best F1 (every tie)",
                (12, 2),
                ("sans-serif", 14).into_font().color(&BLACK),
            ))
            .map_err(|e| anyhow!("{e}"))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            // Cells are centred on integer positions so each label sits
            // under its cell.
            .build_cartesian_2d(-0.5..SIGMAS.len() as f64 - 0.5, -0.5..THETAS.len() as f64 - 0.5)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("sigma (px)")
            .y_desc("theta (min. match confidence)")
            .x_labels(SIGMAS.len())
            .y_labels(THETAS.len())
            .x_label_formatter(&|x| label(*x, &SIGMAS))
            .y_label_formatter(&|y| label(*y, &THETAS))
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        let best = rows.iter().map(|r| r.scores.f1).fold(f64::NEG_INFINITY, f64::max);
        for r in rows {
            let (Some(x), Some(y)) = (SIGMAS.iter().position(|&s| s == r.sigma), THETAS.iter().position(|&t| t == r.theta)) else {
                continue;
            };
            let colour = ViridisRGB::get_color(r.scores.f1.clamp(0.0, 1.0));
            let (x, y) = (x as f64, y as f64);
            let cell = [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)];
            chart.draw_series(std::iter::once(Rectangle::new(cell, colour.filled()))).map_err(|e| anyhow!("{e}"))?;
            if r.scores.f1 == best {
                chart.draw_series(std::iter::once(Rectangle::new(cell, RED.stroke_width(3)))).map_err(|e| anyhow!("{e}"))?;
            }
            let text_colour = if r.scores.f1 > 0.6 { BLACK } else { WHITE };
            let (px, py) = chart.backend_coord(&(x - 0.5, y + 0.5));
            let (qx, qy) = chart.backend_coord(&(x + 0.5, y - 0.5));
            root.draw(&Text::new(
                format!("{:.1}", 100.0 * r.scores.f1),
                ((px + qx) / 2 - 16, (py + qy) / 2 - 8),
                ("sans-serif", 16).into_font().color(&text_colour),
            ))
            .map_err(|e| anyhow!("{e}"))?;
        }
        whole.present().map_err(|e| anyhow!("{e}"))?;
    }
    let img = RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow!("heatmap buffer"))?;
    save_png(path, &img)
}

/// One method's line of the robustness plot: F1 (0..1) per calibration
/// error level, the mean over pairs and seeds and the worst pair.
pub struct RobustnessSeries {
    /// Method name for the legend.
    pub name: String,
    /// Mean F1 per level.
    pub mean: Vec<f64>,
    /// Worst F1 per level.
    pub worst: Vec<f64>,
}

/// F1 against calibration error: one colour per method, the mean as a solid
/// line with dots, the worst pair dashed.
pub fn robustness_plot(path: &Path, title: &str, levels: &[String], series: &[RobustnessSeries]) -> Result<()> {
    register_font();
    let (w, h) = (860u32, 480u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let n = levels.len().max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(52)
            .build_cartesian_2d(-0.3..(n as f64 - 0.7), 0.0..100.0)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("calibration error (rotation, camera centre)")
            .y_desc("F1 %")
            .x_labels(n)
            .x_label_formatter(&|x| {
                let k = x.round();
                if (x - k).abs() < 1e-6 && k >= 0.0 { levels.get(k as usize).cloned().unwrap_or_default() } else { String::new() }
            })
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        // Distinct, print-friendly colours; earlier series are drawn wider so
        // a later one lying on top of them (fused on geometric) leaves them visible.
        let colours =
            [RGBColor(127, 127, 127), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(255, 127, 14), RGBColor(31, 119, 180)];
        for (k, s) in series.iter().enumerate() {
            let colour = colours[k % colours.len()].to_rgba();
            let width = 2 + 2 * (series.len() - k) as u32;
            let mean: Vec<(f64, f64)> = s.mean.iter().enumerate().map(|(x, v)| (x as f64, 100.0 * v)).collect();
            let worst: Vec<(f64, f64)> = s.worst.iter().enumerate().map(|(x, v)| (x as f64, 100.0 * v)).collect();
            chart
                .draw_series(LineSeries::new(mean.clone(), colour.stroke_width(width)))
                .map_err(|e| anyhow!("{e}"))?
                .label(format!("{} (mean; dashed: worst pair)", s.name))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3)));
            chart.draw_series(mean.iter().map(|&p| Circle::new(p, 2 + width, colour.filled()))).map_err(|e| anyhow!("{e}"))?;
            chart
                .draw_series(DashedLineSeries::new(worst, 6, 4, colour.stroke_width(2)))
                .map_err(|e| anyhow!("{e}"))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    let img = RgbImage::from_raw(w, h, buf).ok_or_else(|| anyhow!("plot buffer"))?;
    save_png(path, &img)
}

/// The grid value at an integer axis position, blank between cells.
fn label(pos: f64, values: &[f64]) -> String {
    let k = pos.round();
    if (pos - k).abs() > 1e-6 || k < 0.0 {
        return String::new();
    }
    values.get(k as usize).map_or(String::new(), |v| v.to_string())
}

/// Distinct colours for predicted identities.
pub(crate) const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [148, 103, 189],
    [23, 190, 207],
    [188, 189, 34],
    [227, 119, 194],
    [140, 86, 75],
    [255, 215, 0],
    [0, 128, 128],
    [255, 99, 71],
];

pub(crate) fn thick_rect(img: &mut RgbImage, b: &mvassoc_geometry::PixelBox, colour: Rgb<u8>, dx: i32) {
    for k in 0..3 {
        let x0 = b.xmin.round() as i32 - k + dx;
        let y0 = b.ymin.round() as i32 - k;
        let w = (b.xmax - b.xmin).round().max(1.0) as u32 + 2 * k as u32;
        let h = (b.ymax - b.ymin).round().max(1.0) as u32 + 2 * k as u32;
        draw_hollow_rect_mut(img, Rect::at(x0, y0).of_size(w, h), colour);
    }
}

/// Views a and b side by side; associated boxes share a colour and are
/// linked (green when the ground truth agrees, red when not); boxes left
/// unassociated are grey.
pub fn association_figure(va: &RgbImage, vb: &RgbImage, pf: &PairFrame, pairs: &[(usize, usize)]) -> RgbImage {
    let (wa, h) = (va.width(), va.height().max(vb.height()));
    let mut img = RgbImage::from_pixel(wa + vb.width(), h, Rgb([0, 0, 0]));
    image::imageops::replace(&mut img, va, 0, 0);
    image::imageops::replace(&mut img, vb, wa as i64, 0);
    let grey = Rgb([160, 160, 160]);
    for b in &pf.boxes_a {
        thick_rect(&mut img, b, grey, 0);
    }
    for b in &pf.boxes_b {
        thick_rect(&mut img, b, grey, wa as i32);
    }
    for (k, &(i, j)) in pairs.iter().enumerate() {
        let c = Rgb(PALETTE[k % PALETTE.len()]);
        thick_rect(&mut img, &pf.boxes_a[i], c, 0);
        thick_rect(&mut img, &pf.boxes_b[j], c, wa as i32);
        let correct = pf.ids_a[i] == pf.ids_b[j];
        let link = if correct { Rgb([0, 220, 0]) } else { Rgb([230, 0, 0]) };
        let (pa, pb) = (pf.boxes_a[i], pf.boxes_b[j]);
        let from = (((pa.xmin + pa.xmax) / 2.0) as f32, ((pa.ymin + pa.ymax) / 2.0) as f32);
        let to = (((pb.xmin + pb.xmax) / 2.0) as f32 + wa as f32, ((pb.ymin + pb.ymax) / 2.0) as f32);
        for o in -1..=1 {
            draw_line_segment_mut(&mut img, (from.0, from.1 + o as f32), (to.0, to.1 + o as f32), link);
        }
    }
    img
}

/// View a warped onto view b by `h_ba` (b -> a), blended 50/50 over view b
/// inside b's overlap mask; outside it, view b dimmed. The images are as given
/// and `h_ba` maps ideal pixels: a pixel of b is undistorted by `cam_b`, carried
/// to a, and distorted by `cam_a` before sampling (docs/METHOD.md §0.1).
pub fn warp_blend(
    va: &RgbImage,
    vb: &RgbImage,
    cam_a: &mvassoc_geometry::Camera,
    cam_b: &mvassoc_geometry::Camera,
    h_ba: &Homography,
    mask_b: &Mask,
) -> RgbImage {
    let mut out = vb.clone();
    for (x, y, px) in out.enumerate_pixels_mut() {
        let inside = x < mask_b.width && y < mask_b.height && mask_b.get(x, y);
        let warped = if inside {
            h_ba.apply(&cam_b.undistort_pixel(&Pixel::new(x as f64, y as f64)))
                .and_then(|p| cam_a.distort_pixel(&p))
                .and_then(|p| sample(va, p.x, p.y))
        } else {
            None
        };
        match warped {
            Some(w) => {
                for c in 0..3 {
                    px[c] = ((px[c] as u16 + w[c] as u16) / 2) as u8;
                }
            }
            None => {
                for c in 0..3 {
                    px[c] /= 3;
                }
            }
        }
    }
    out
}

fn sample(img: &RgbImage, x: f64, y: f64) -> Option<[u8; 3]> {
    let (xi, yi) = (x.round(), y.round());
    if xi < 0.0 || yi < 0.0 || xi >= img.width() as f64 || yi >= img.height() as f64 {
        return None;
    }
    Some(img.get_pixel(xi as u32, yi as u32).0)
}

/// Halves an image (figures stay small).
pub fn half(img: &RgbImage) -> RgbImage {
    image::imageops::resize(img, img.width() / 2, img.height() / 2, image::imageops::FilterType::Triangle)
}

/// Writes the paper-style figures of frame `t` of a prepared pair into
/// `dir`: `assoc_A-B_FRAME.png` (association) and `warp_A-B_FRAME.png`
/// (view a warped onto b). Returns the two paths.
pub fn draw_pair_frame(
    ds: &mvassoc_datasets::Dataset,
    geom: &crate::pair::PairGeometry,
    prep: &crate::method::PreparedPair,
    t: usize,
    method: crate::method::Method,
    cfg: &crate::method::Config,
    dir: &Path,
) -> Result<[std::path::PathBuf; 2]> {
    let f = mvassoc_datasets::FrameId(prep.frame_ids[t]);
    let va = crate::views::load_view(ds, geom.a, f, geom.cam_a.size)?;
    let vb = crate::views::load_view(ds, geom.b, f, geom.cam_b.size)?;
    let pairs = prep.associate(t, method, cfg);
    let tag = format!("{}-{}_{f}", geom.a.one_based(), geom.b.one_based());
    let assoc = dir.join(format!("assoc_{tag}.png"));
    let warp = dir.join(format!("warp_{tag}.png"));
    save_png(&assoc, &half(&association_figure(&va.rgb, &vb.rgb, &prep.frames[t], &pairs)))?;
    save_png(&warp, &half(&warp_blend(&va.rgb, &vb.rgb, &geom.cam_a, &geom.cam_b, &geom.h_ba, geom.masks().1)))?;
    Ok([assoc, warp])
}

#[cfg(test)]
mod tests {
    use super::*;
    use mvassoc_geometry::PixelBox;

    #[test]
    fn heatmap_is_written() {
        let rows: Vec<GridRow> = THETAS
            .iter()
            .flat_map(|&t| SIGMAS.iter().map(move |&s| GridRow {
                pair: mvassoc_assoc::eval::CameraPair::new(mvassoc_datasets::CameraIndex(0), mvassoc_datasets::CameraIndex(3)),
                metric: crate::method::Method::M4,
                theta: t,
                sigma: s,
                scores: mvassoc_assoc::counts::Scores { frames: 3, tp: 1, fp: 0, fn_: 0, precision: 1.0, recall: 1.0, f1: (t + s / 40.0) / 2.0 },
            }))
            .collect();
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("h.png");
        f1_heatmap(&p, "pair 1,4 M4", &rows.iter().collect::<Vec<_>>()).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!((img.width(), img.height()), (720, 444), "the heatmap with its legend line");
        // Not a blank picture.
        let distinct: std::collections::HashSet<_> = img.pixels().map(|p| p.0).collect();
        assert!(distinct.len() > 20);
    }

    #[test]
    fn association_figure_colours_links() {
        let va = RgbImage::new(100, 80);
        let vb = RgbImage::new(100, 80);
        let b = PixelBox { xmin: 10.0, ymin: 10.0, xmax: 30.0, ymax: 60.0 };
        let pf = PairFrame { boxes_a: vec![b], boxes_b: vec![b], ids_a: vec![1], ids_b: vec![2] };
        let img = association_figure(&va, &vb, &pf, &[(0, 0)]);
        assert_eq!(img.width(), 200);
        // The link between the two box centres is red: ids differ.
        assert_eq!(img.get_pixel(100, 35).0, [230, 0, 0]);
    }
}
