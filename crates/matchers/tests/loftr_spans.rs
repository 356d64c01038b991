//! The masked backbone: with overlap masks, LoFTR's ResNet runs only on the receptive field
//! of the unmasked coarse cells (plus the fine branch's margin). Those cells' features must be
//! bit-identical to the whole-image computation (kornia computes everything, then masks).

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use mvassoc_matchers::loftr::{self, Loftr, LoftrConfig};
use mvassoc_matchers::Mask;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/matchers/loftr")
}

fn mask(p: &Path) -> Mask {
    let g = image::open(p).unwrap().to_luma8();
    Mask { width: g.width(), height: g.height(), data: g.as_raw().iter().map(|&v| v > 127).collect() }
}

fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

#[test]
fn masked_backbone_equals_the_whole_image_on_the_needed_cells() {
    let d = dir();
    let cfg = LoftrConfig::from_json_file(&d.join("config.json")).unwrap();
    let model = Loftr::load(&d.join("loftr_random.pt"), cfg, &Device::Cpu).unwrap();
    let bb = &model.parts.backbone;
    // the fixture's own masks (which leave only a few cells' receptive fields out) and a
    // triangle over the lower left 40 % of the view, like a ground-plane overlap
    for (img, m) in [("img0.png", Some("mask0.png")), ("img1.png", Some("mask1.png")), ("img0.png", None)] {
        let mut g = image::open(d.join(img)).unwrap().to_luma8();
        if m.is_none() {
            // at 640x480 the receptive-field margins are a smaller share of the view
            g = image::imageops::resize(&g, 640, 480, image::imageops::FilterType::Triangle);
        }
        let (w, h) = (g.width() as f32, g.height() as f32);
        let m = match m {
            Some(f) => mask(&d.join(f)),
            None => Mask {
                width: g.width(),
                height: g.height(),
                data: (0..g.height())
                    .flat_map(|y| (0..g.width()).map(move |x| x as f32 / w + (1.0 - y as f32 / h) < 0.9))
                    .collect(),
            },
        };
        let x = model.image_tensor(&mvassoc_matchers::MatcherImage::from_gray(&g)).unwrap();
        let (hc, wc) = (loftr::coarse_len(g.height() as usize), loftr::coarse_len(g.width() as usize));
        let cm = Loftr::coarse_mask(&m);
        let need = loftr::coarse_need(&cm, None, hc, wc);
        // every unmasked cell is needed
        for (i, &v) in cm.iter().enumerate() {
            let (y, xx) = (i / wc, i % wc);
            assert!(!v || (need.0[y].0 <= xx && xx < need.0[y].1), "cell {y},{xx}");
        }
        let full = bb.forward_coarse(&x).unwrap();
        let (part, frac) = bb.forward_coarse_spans(&x, &need).unwrap();
        assert!(frac <= 1.0);
        let (a, b) = (values(&full.x3_out), values(&part.x3_out));
        let c = full.x3_out.dims()[1];
        let mut n = 0;
        for ch in 0..c {
            for (y, &(lo, hi)) in need.0.iter().enumerate() {
                for xx in lo..hi {
                    let i = (ch * hc + y) * wc + xx;
                    assert_eq!(a[i].to_bits(), b[i].to_bits(), "{img}: channel {ch} cell {y},{xx}");
                    n += 1;
                }
            }
        }
        assert!(n > 0);
        if m.data.iter().filter(|&&v| v).count() * 10 < m.data.len() * 5 {
            assert!(frac < 0.8, "a 40 % mask should leave part of the backbone out ({frac})");
        }
        eprintln!("{img}: {} of {} cells needed, backbone on {:.0}% of the pixels, identical", need.area(), hc * wc, 100.0 * frac);
    }
}
