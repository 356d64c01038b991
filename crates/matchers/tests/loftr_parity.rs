//! LoFTR parity against kornia 0.9.x (fixtures written by `tools/loftr_fixtures.py`, random
//! weights from a fixed seed, real image pair). The reduced configuration (`fixtures/matchers/loftr`,
//! committed) runs in CI; the full outdoor configuration's fixtures are too large to commit, so
//! its test is `#[ignore]`d: `python3 tools/loftr_fixtures.py --full` writes them to
//! `$MVASSOC_LOFTR_FULL_FIXTURES` (default `target/fixtures-loftr-full`), then run it with
//! `--include-ignored`.
//!
//! Tolerances (issue 5): maps within 1e-4 relative (max |a - b| / max |b|), identical coarse
//! match sets, fine keypoints within 0.05 px, confidences within 1e-4 relative.
//!
//! Confidences: kornia's float32 run is itself not exact. The fixtures also hold the float64 run
//! of the same model (`*_f64*.npy`, `tools/loftr_fixtures.py --f64`), and the 1e-4 is asserted
//! against that. Measured (reduced config, unmasked / masked), max-normalised over all 1200 rows
//! (`MVASSOC_LOFTR_F64_DUMP`, below): kornia f32 vs f64 4.8e-5 / 3.8e-5 (the floor of a float32
//! implementation), ours vs f64 1.6e-5 / 1.9e-5, ours vs kornia f32 6.0e-5 / 4.4e-5. Most of it
//! is the float32 similarity GEMM: |sim| reaches 277 with all terms of one sign, the 64-term
//! float32 sum is ~1.3e-4 off, and conf ~ exp(2 sim) turns that into ~2e-4 per cell; our coarse
//! matching fed kornia's float64 features is 2.1e-5 / 3.1e-5 from the float64 matrix.
//! (Numbers at commit eae8b0e's backbone/transformer; they move with those: with later,
//! uncommitted transformer edits, masked ours vs f64 read 6.4e-5 over all rows.)

use std::path::{Path, PathBuf};

use candle_core::{Device, IndexOp, Tensor};
use mvassoc_matchers::loftr::{coarse_matching, position_encoding, Loftr, LoftrConfig, LoftrOutput, Trace};
use mvassoc_matchers::{Mask, Matcher, MatcherImage, PixelBox};

fn red_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/matchers/loftr")
}

/// The full outdoor configuration's fixtures: `$MVASSOC_LOFTR_FULL_FIXTURES`, else
/// `target/fixtures-loftr-full` of the workspace (where `tools/loftr_fixtures.py --full` writes).
fn full_dir() -> PathBuf {
    match std::env::var_os("MVASSOC_LOFTR_FULL_FIXTURES").filter(|v| !v.is_empty()) {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/fixtures-loftr-full"),
    }
}

/// `[x0, y0, x1, y1]` as a box (f32 to f64 is exact: the same edges as the f32 filters here).
fn pixel_box(b: &[f32; 4]) -> PixelBox {
    PixelBox { xmin: b[0].into(), ymin: b[1].into(), xmax: b[2].into(), ymax: b[3].into() }
}

fn npy(dir: &Path, name: &str) -> Tensor {
    Tensor::read_npy(dir.join(format!("{name}.npy"))).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn f32s(t: &Tensor) -> Vec<f32> {
    t.to_dtype(candle_core::DType::F32).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

fn ints(t: &Tensor) -> Vec<usize> {
    t.to_dtype(candle_core::DType::I64).unwrap().flatten_all().unwrap().to_vec1::<i64>().unwrap().iter().map(|&v| v as usize).collect()
}

/// max |a - b| / max |b|
fn rel(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let m = b.iter().fold(0f32, |p, &q| p.max(q.abs())).max(1e-30);
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max) / m
}

fn check(name: &str, a: &[f32], b: &[f32], tol: f32) -> f32 {
    let r = rel(a, b);
    eprintln!("{name}: rel {r:.3e}");
    assert!(r <= tol, "{name}: relative difference {r:e} > {tol:e}");
    r
}

fn load_gray(p: &Path) -> image::GrayImage {
    image::open(p).unwrap().to_luma8()
}

fn load_mask(p: &Path) -> Mask {
    let g = load_gray(p);
    Mask { width: g.width(), height: g.height(), data: g.as_raw().iter().map(|&v| v > 127).collect() }
}

struct Fx {
    dir: PathBuf,
    model: Loftr,
    a: MatcherImage,
    b: MatcherImage,
    m0: Mask,
    m1: Mask,
}

fn fixture(dir: PathBuf, weights: &str) -> Fx {
    let cfg = LoftrConfig::from_json_file(&dir.join("config.json")).unwrap();
    let model = Loftr::load(&dir.join(weights), cfg, &Device::Cpu).unwrap();
    // grayscale PNGs, fed to kornia as `img / 255`
    let a = MatcherImage::from_gray(&load_gray(&dir.join("img0.png")));
    let b = MatcherImage::from_gray(&load_gray(&dir.join("img1.png")));
    let m0 = load_mask(&dir.join("mask0.png"));
    let m1 = load_mask(&dir.join("mask1.png"));
    Fx { dir, model, a, b, m0, m1 }
}

fn run(fx: &Fx, masked: bool) -> (LoftrOutput, Trace) {
    let mut tr = Trace::default();
    let i0 = fx.model.image_tensor(&fx.a).unwrap();
    let i1 = fx.model.image_tensor(&fx.b).unwrap();
    let masks = if masked { Some((&fx.m0, &fx.m1)) } else { None };
    let o = fx.model.run(&i0, &i1, masks, None, Some(&mut tr)).unwrap();
    (o, tr)
}

/// Our confidence rows, laid out over the whole grids like kornia's `conf_matrix`.
struct RowsRef<'a> {
    f0s: &'a Tensor,
    f1t: &'a Tensor,
    temp: f32,
    st: &'a coarse_matching::DualSoftmaxStats,
    ids0: &'a [usize],
    ids1: &'a [usize],
}

impl RowsRef<'_> {
    /// (ours, reference) over the rows `rows` (grid indices) that are unmasked; `reference` holds
    /// one row per entry of `rows` (masked rows, absent here, must be zero in kornia).
    fn compare(&self, rows: &[usize], reference: &Tensor) -> (Vec<f32>, Vec<f32>) {
        let s_full = reference.dim(1).unwrap();
        let (mut mine, mut sel) = (vec![], vec![]);
        for (k, &gi) in rows.iter().enumerate() {
            let rr = f32s(&reference.i(k).unwrap());
            match self.ids0.iter().position(|&v| v == gi) {
                Some(a) => {
                    let row = coarse_matching::conf_rows(self.f0s, self.f1t, self.temp, self.st, &[a]).unwrap().remove(0);
                    let mut full = vec![0f32; s_full];
                    for (b, &j) in self.ids1.iter().enumerate() {
                        full[j] = row[b];
                    }
                    mine.extend(full);
                    sel.extend(rr);
                }
                None => assert!(rr.iter().all(|&v| v == 0.0), "masked row {gi} not zero in kornia"),
            }
        }
        (mine, sel)
    }
}

/// `conf_tol`: max-normalised confidence tolerance (1e-4 for the reduced config; the full
/// config's sharper softmax, sims up to ~100, turns 2e-6 feature differences into ~1.3e-4).
fn check_all(fx: &Fx, crop: (usize, usize, usize), conf_tol: f32, f64_tol: Option<f32>) {
    let d = &fx.dir;
    for masked in [false, true] {
        let tag = if masked { "_masked" } else { "" };
        let (o, tr) = run(fx, masked);
        if !masked {
            // backbone coarse (2, C, Hc, Wc), fine crop and statistics
            let bc = npy(d, "backbone_coarse");
            check("backbone coarse 0", &f32s(tr.coarse0.as_ref().unwrap()), &f32s(&bc.i(0..1).unwrap()), 1e-4);
            check("backbone coarse 1", &f32s(tr.coarse1.as_ref().unwrap()), &f32s(&bc.i(1..2).unwrap()), 1e-4);
            let fc = npy(d, "backbone_fine_crop");
            let (y0, x0, s) = crop;
            for (k, f) in [tr.fine0.as_ref().unwrap(), tr.fine1.as_ref().unwrap()].iter().enumerate() {
                let c = f.narrow(2, y0, s).unwrap().narrow(3, x0, s).unwrap();
                check(&format!("backbone fine crop {k}"), &f32s(&c), &f32s(&fc.i(k..k + 1).unwrap()), 1e-4);
            }
            let st = f32s(&npy(d, "backbone_fine_stats"));
            let both = Tensor::cat(&[tr.fine0.as_ref().unwrap(), tr.fine1.as_ref().unwrap()], 0).unwrap().to_dtype(candle_core::DType::F64).unwrap();
            let mine = [
                f32s(&both.sum_all().unwrap())[0],
                f32s(&both.abs().unwrap().sum_all().unwrap())[0],
                f32s(&both.sqr().unwrap().sum_all().unwrap())[0],
            ];
            for k in 1..3 {
                let r = (mine[k] - st[k]).abs() / st[k].abs();
                eprintln!("backbone fine stat {k}: rel {r:.3e}");
                assert!(r < 1e-4);
            }
        }
        // transformer outputs of the unmasked tokens
        let (t0, ids0) = tr.tr0.as_ref().unwrap();
        let (t1, ids1) = tr.tr1.as_ref().unwrap();
        let sel = |t: Tensor, ids: &[usize]| {
            let ix = Tensor::from_vec(ids.iter().map(|&i| i as u32).collect::<Vec<_>>(), ids.len(), &Device::Cpu).unwrap();
            t.index_select(&ix, 0).unwrap()
        };
        let r0 = sel(npy(d, &format!("coarse_tr0{tag}")), ids0);
        let r1 = sel(npy(d, &format!("coarse_tr1{tag}")), ids1);
        check(&format!("coarse transformer 0{tag}"), &f32s(t0), &f32s(&r0), 1e-4);
        check(&format!("coarse transformer 1{tag}"), &f32s(t1), &f32s(&r1), 1e-4);
        // rows of the confidence matrix (masked cells: kornia 0, absent here)
        let (f0s, f1t) = coarse_matching::scaled_features(t0, t1).unwrap();
        let temp = fx.model.cfg.match_coarse.dsmax_temperature as f32;
        let stt = coarse_matching::dual_softmax_stats(&f0s, &f1t, temp).unwrap();
        let rows_idx = ints(&npy(d, &format!("conf_rows_idx{tag}")));
        let ref_rows = npy(d, &format!("conf_rows{tag}"));
        let rr = RowsRef { f0s: &f0s, f1t: &f1t, temp, st: &stt, ids0, ids1 };
        let (mine_rows, ref_sel) = rr.compare(&rows_idx, &ref_rows);
        // conf = exp(2 sim - lse_row - lse_col) amplifies the ~1e-6 feature differences by
        // 2 |sim| (up to ~100 here): 3x the match-confidence tolerance against kornia's float32.
        check(&format!("confidence rows{tag} vs kornia f32"), &mine_rows, &ref_sel, 3.0 * conf_tol);
        // against the float64 run of the same model (weights and inputs cast exactly), i.e. the
        // exact confidences up to float32 rounding: issue 5's 1e-4, where a float64 reference exists
        if let Some(f64_tol) = f64_tol {
            let rows64 = ints(&npy(d, &format!("conf_rows_f64_idx{tag}")));
            let ref64 = npy(d, &format!("conf_rows_f64{tag}"));
            let (mine64, sel64) = rr.compare(&rows64, &ref64);
            check(&format!("confidence rows{tag} vs kornia f64"), &mine64, &sel64, f64_tol);
            // kornia's own float32 deviation on the same rows (the floor), for the log
            let pos: Vec<usize> = rows64.iter().map(|g| rows_idx.iter().position(|v| v == g).unwrap()).collect();
            let k32: Vec<f32> = pos.iter().flat_map(|&k| f32s(&ref_rows.i(k).unwrap())).collect();
            eprintln!("  (kornia f32 vs f64 on these rows: rel {:.3e})", rel(&k32, &f32s(&ref64)));
            // coarse transformer outputs at sampled tokens
            for (k, (t, ids)) in [(t0, ids0), (t1, ids1)].into_iter().enumerate() {
                let r64 = npy(d, &format!("coarse_tr{k}_f64{tag}"));
                let r32 = npy(d, &format!("coarse_tr{k}{tag}"));
                let toks: Vec<usize> = if k == 0 { rows_idx.clone() } else { (0..r32.dim(0).unwrap()).step_by(29).collect() };
                let (mut a, mut b, mut c) = (vec![], vec![], vec![]);
                for (q, &g) in toks.iter().enumerate() {
                    if let Some(p) = ids.iter().position(|&v| v == g) {
                        a.extend(f32s(&t.i(p).unwrap()));
                        b.extend(f32s(&r64.i(q).unwrap()));
                        c.extend(f32s(&r32.i(g).unwrap()));
                    }
                }
                eprintln!(
                    "coarse transformer {k}{tag} at {} tokens: ours vs f64 rel {:.3e}, kornia f32 vs f64 rel {:.3e}",
                    a.len() / t.dim(1).unwrap(),
                    rel(&a, &b),
                    rel(&c, &b)
                );
            }
        }
        if let Ok(dump) = std::env::var("MVASSOC_LOFTR_F64_DUMP") {
            // analysis only (tools/loftr_fixtures.py --f64-dump): every row of the matrices
            let dump = Path::new(&dump);
            let all: Vec<usize> = (0..ref_rows.dim(1).unwrap()).collect();
            for (name, file) in [("f64", "conf64"), ("f32", "conf32")] {
                let m = npy(dump, &format!("{file}{tag}"));
                let (a, b) = rr.compare(&all, &m);
                eprintln!("  all confidence rows{tag}: ours vs kornia {name} rel {:.3e}", rel(&a, &b));
            }
            let (m64, m32) = (npy(dump, &format!("conf64{tag}")), npy(dump, &format!("conf32{tag}")));
            eprintln!("  all confidence rows{tag}: kornia f32 vs f64 rel {:.3e}", rel(&f32s(&m32), &f32s(&m64)));
            // our coarse matching alone: fed kornia's float64 transformer outputs (rounded to f32)
            let sel = |t: Tensor, ids: &[usize]| {
                let ix = Tensor::from_vec(ids.iter().map(|&i| i as u32).collect::<Vec<_>>(), ids.len(), &Device::Cpu).unwrap();
                t.index_select(&ix, 0).unwrap().to_dtype(candle_core::DType::F32).unwrap()
            };
            let g0 = sel(npy(dump, &format!("coarse_tr0_64{tag}")), ids0);
            let g1 = sel(npy(dump, &format!("coarse_tr1_64{tag}")), ids1);
            let (g0s, g1t) = coarse_matching::scaled_features(&g0, &g1).unwrap();
            let gst = coarse_matching::dual_softmax_stats(&g0s, &g1t, temp).unwrap();
            let gr = RowsRef { f0s: &g0s, f1t: &g1t, temp, st: &gst, ids0, ids1 };
            let (a, b) = gr.compare(&all, &m64);
            let pm = a.iter().zip(&b).filter(|(_, &y)| y > 1e-3).map(|(x, y)| (x - y).abs() / y).fold(0f32, f32::max);
            eprintln!("  coarse matching alone on f64 features{tag}: rel {:.3e}, per cell (conf > 1e-3) {pm:.3e}", rel(&a, &b));
            let (a, b) = rr.compare(&all, &m64);
            let pm = a.iter().zip(&b).filter(|(_, &y)| y > 1e-3).map(|(x, y)| (x - y).abs() / y).fold(0f32, f32::max);
            let m32v = f32s(&m32);
            let m64v = f32s(&m64);
            let pk = m32v.iter().zip(&m64v).filter(|(_, &y)| y > 1e-3).map(|(x, y)| (x - y).abs() / y).fold(0f32, f32::max);
            eprintln!("  per cell (conf > 1e-3) vs f64{tag}: ours {pm:.3e}, kornia f32 {pk:.3e}");
        }
        // coarse match sets
        let ri = ints(&npy(d, &format!("i_ids{tag}")));
        let rj = ints(&npy(d, &format!("j_ids{tag}")));
        assert_eq!(o.i_ids, ri, "i_ids{tag}");
        assert_eq!(o.j_ids, rj, "j_ids{tag}");
        eprintln!("{} coarse matches{tag} identical", ri.len());
        assert!(!ri.is_empty());
        check(&format!("mconf{tag}"), &o.confidence, &f32s(&npy(d, &format!("mconf{tag}"))), conf_tol);
        // Per match the relative difference is larger: conf = exp(2 sim - ...) with sim up to
        // |<f0, f1>| / (C T) ~ 50, so a 1e-6 relative feature difference moves log(conf) by ~1e-4.
        let pm = o
            .confidence
            .iter()
            .zip(f32s(&npy(d, &format!("mconf{tag}"))))
            .map(|(a, b)| (a - b).abs() / b.abs())
            .fold(0f32, f32::max);
        eprintln!("mconf{tag}: max per-match relative difference {pm:.3e}");
        assert!(pm <= 5.0 * conf_tol, "mconf per match {pm}");
        if let Some(f64_tol) = f64_tol {
            let m64 = f32s(&npy(d, &format!("mconf_f64{tag}")));
            let m32 = f32s(&npy(d, &format!("mconf{tag}")));
            check(&format!("mconf{tag} vs kornia f64"), &o.confidence, &m64, f64_tol);
            let pm = |a: &[f32]| a.iter().zip(&m64).map(|(a, b)| (a - b).abs() / b.abs()).fold(0f32, f32::max);
            // per match, kornia's own float32 run is 1.2e-4 away (masked); the same 5x as above
            assert!(pm(&o.confidence) <= 5.0 * f64_tol, "mconf per match vs f64 {}", pm(&o.confidence));
            eprintln!(
                "mconf{tag} vs f64: max per-match relative difference ours {:.3e}, kornia f32 {:.3e}, kornia f32 max-normalised {:.3e}",
                pm(&o.confidence),
                pm(&m32),
                rel(&m32, &m64)
            );
        }
        let k0 = f32s(&npy(d, &format!("kpts0{tag}")));
        let k1 = f32s(&npy(d, &format!("kpts1{tag}")));
        let mine0: Vec<f32> = o.keypoints0.iter().flatten().copied().collect();
        let mine1: Vec<f32> = o.keypoints1.iter().flatten().copied().collect();
        assert_eq!(mine0, k0);
        let dmax = mine1.iter().zip(&k1).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        eprintln!("fine keypoints{tag}: max |diff| {dmax:.3e} px");
        assert!(dmax <= 0.05, "fine keypoints differ by {dmax} px");
        let (ft0, ft1) = tr.fine_tr.as_ref().unwrap();
        let n = ft0.dim(0).unwrap().min(16);
        check(&format!("fine transformer 0{tag}"), &f32s(&ft0.narrow(0, 0, n).unwrap()), &f32s(&npy(d, &format!("fine_tr0{tag}"))), 1e-4);
        check(&format!("fine transformer 1{tag}"), &f32s(&ft1.narrow(0, 0, n).unwrap()), &f32s(&npy(d, &format!("fine_tr1{tag}"))), 1e-4);

        // Matcher output: OpenCV convention = kornia's reference frame - 0.5
        let masks = if masked { Some((&fx.m0, &fx.m1)) } else { None };
        let c = fx.model.match_pair(&fx.a, &fx.b, masks).unwrap();
        assert_eq!(c.len(), o.confidence.len());
        for (k, m) in c.iter().enumerate() {
            assert_eq!(m.pa, [o.keypoints0[k][0] - 0.5, o.keypoints0[k][1] - 0.5]);
            assert_eq!(m.pb, [o.keypoints1[k][0] - 0.5, o.keypoints1[k][1] - 0.5]);
            assert!((0.0..=1.0).contains(&m.confidence));
        }
        // association setting: boxes over part of image a, fine stage only there
        let (w, h) = (fx.a.width() as f32, fx.a.height() as f32);
        let corners = [[0.1 * w, 0.2 * h, 0.45 * w, 0.9 * h], [0.5 * w, 0.1 * h, 0.8 * w, 0.5 * h]];
        let inb: Vec<_> = c
            .iter()
            .filter(|m| corners.iter().any(|b| m.pa[0] >= b[0] && m.pa[0] <= b[2] && m.pa[1] >= b[1] && m.pa[1] <= b[3]))
            .copied()
            .collect();
        let boxes: Vec<PixelBox> = corners.iter().map(pixel_box).collect();
        let rb = fx.model.match_pair_in_boxes(&fx.a, &fx.b, masks, &boxes).unwrap();
        assert_eq!(rb.len(), inb.len());
        let dd = rb.iter().zip(&inb).map(|(x, y)| (x.pb[0] - y.pb[0]).abs().max((x.pb[1] - y.pb[1]).abs())).fold(0f32, f32::max);
        eprintln!("box-restricted{tag}: {} of {} matches, max |pb diff| {dd:e}", rb.len(), c.len());
        // bit-identical: the fine regions start at even rows/cols, so every conv (Winograd 2x2
        // tiles included) rounds as on the whole map
        assert_eq!(rb, inb);
        assert_eq!(dd, 0.0);
        // what the box affinities count: pa in a box of a or pb in a box of b
        let (wb, hb) = (fx.b.width() as f32, fx.b.height() as f32);
        let boxes_b: Vec<PixelBox> =
            [[0.05 * wb, 0.5 * hb, 0.5 * wb, 0.95 * hb], [0.6 * wb, 0.05 * hb, 0.95 * wb, 0.6 * hb]].iter().map(pixel_box).collect();
        let ab = mvassoc_matchers::BoxesAB { a: &boxes, b: &boxes_b };
        let want = mvassoc_matchers::filter_for_boxes(c.clone(), ab);
        let only_b = want.iter().filter(|m| !mvassoc_matchers::in_any_box(m.pa, &boxes)).count();
        let got = fx.model.match_pair_for_boxes(&fx.a, &fx.b, masks, ab).unwrap();
        eprintln!("boxes of a or b{tag}: {} of {} matches ({only_b} through b's boxes only)", got.len(), c.len());
        assert_eq!(got, want);
        assert!(only_b > 0, "the boxes of b should add matches");
    }
}

#[test]
fn position_encoding_both_settings() {
    let d = red_dir();
    for fix in [false, true] {
        let r = npy(&d, &format!("pe64_fix{}", fix as u8));
        let m = position_encoding::position_encoding(64, 30, 40, fix, &Device::Cpu).unwrap();
        let diff = f32s(&m).iter().zip(f32s(&r)).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        eprintln!("pe temp_bug_fix={fix}: max abs diff {diff:e}");
        assert!(diff < 2e-5);
    }
}

#[test]
fn reduced_config_parity() {
    let fx = fixture(red_dir(), "loftr_random.pt");
    check_all(&fx, (20, 30, 32), 1e-4, Some(1e-4));
}

#[test]
#[ignore = "needs the full-config fixtures of tools/loftr_fixtures.py --full in $MVASSOC_LOFTR_FULL_FIXTURES (default target/fixtures-loftr-full); run with --include-ignored"]
fn full_outdoor_config_parity() {
    let d = full_dir();
    assert!(
        d.join("loftr_random.pt").exists(),
        "no full-config fixture in {} (write it with `python3 tools/loftr_fixtures.py --full`, or point MVASSOC_LOFTR_FULL_FIXTURES at it)",
        d.display()
    );
    let fx = fixture(d, "loftr_random.pt");
    assert_eq!(fx.model.cfg, {
        let mut c = LoftrConfig::default();
        c.match_coarse.thr = fx.model.cfg.match_coarse.thr;
        c
    });
    check_all(&fx, (40, 60, 32), 5e-4, None);
}

#[test]
fn sizes_not_multiple_of_8_and_box_path() {
    // kornia 0.9 accepts any size (ceil-sized maps, FPN upsampling cropped); no kornia fixture
    // here, only the box-restricted path against the full one and the keypoint bounds.
    let fx = fixture(red_dir(), "loftr_random.pt");
    let a = fx.a.crop(3, 5, 251, 189);
    let b = fx.b.crop(0, 2, 246, 197);
    let full = fx.model.match_pair(&a, &b, None).unwrap();
    assert!(!full.is_empty());
    for c in &full {
        assert!(c.pa[0] >= -0.5 && c.pa[0] < 251.0 && c.pa[1] >= -0.5 && c.pa[1] < 189.0);
        assert!(c.pb[0] > -5.0 && c.pb[0] < 251.0 && c.pb[1] > -5.0 && c.pb[1] < 202.0);
    }
    let boxes = [PixelBox { xmin: 10.0, ymin: 10.0, xmax: 240.0, ymax: 180.0 }];
    let inb: Vec<_> = full.iter().filter(|m| m.pa[0] >= 10.0 && m.pa[0] <= 240.0 && m.pa[1] >= 10.0 && m.pa[1] <= 180.0).copied().collect();
    assert_eq!(fx.model.match_pair_in_boxes(&a, &b, None, &boxes).unwrap(), inb);
}
