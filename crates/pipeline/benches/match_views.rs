//! Matching all 21 pairs of seven views (issue 12's speed goal: the correspondences of a
//! 400-frame sequence in ≤ 10 min on this machine), in the association setting of
//! `mvassoc associate`: working size 1280x720, each pair's overlap masks, only the
//! correspondences that can carry box mass kept (annotation boxes), no cache. A synthetic
//! dataset (25 people, native 1920x1080, `MVASSOC_BENCH_FRAMES` frames, default 3) is rendered
//! once, then the matching stage runs three ways on the same frames:
//!
//! - `per_pair`: the matcher seen only through `match_pair` (every pair runs XFeat's forward
//!   pass on both its views, full mutual nearest neighbours, then the box filter): what the
//!   stage did before views were prepared once per frame;
//! - `shared_views`: each view prepared once per frame (`Matcher::prepare`), full mutual
//!   nearest neighbours, then the box filter;
//! - `shared_views_box_mnn`: the stage as it is (prepared views, and only the similarities that
//!   decide the kept matches).
//!
//! All three must give the same correspondences (checked). Then the mutual-nearest-neighbour
//! step alone on one pair's real features: the previous implementation (candle's matmul, then
//! the arg-maxes of the whole matrix, as `XFeat.match` does), the fused kernel, and the
//! box-restricted one.
//!
//! `cargo bench -p mvassoc-pipeline --bench match_views` (XFeat's weights from the model
//! cache: `mvassoc models fetch xfeat`).

#[path = "../../matchers/benches/timing/mod.rs"]
mod timing;

use std::time::Instant;

use candle_core::{Device, Tensor};
use indicatif::ProgressBar;
use mvassoc_correspondence::{filter_for_boxes, in_any_box, BoxesAB, Correspondence, Grayscale, Mask, MatchError, Matcher, MatcherImage};
use mvassoc_datasets::{CameraIndex, Dataset};
use mvassoc_geometry::ImageSize;
use mvassoc_matchers::xfeat::{mnn, XFeat, XFeatConfig, XFeatMode};
use mvassoc_pipeline::associate::overlapping_pairs;
use mvassoc_pipeline::matching::{match_all, MatchingOptions, PairCorrespondences};
use mvassoc_pipeline::pair::PairGeometry;
use mvassoc_pipeline::views::{boxes_at, load_view};

/// A matcher seen only through `match_pair` (the default `prepare`, `match_prepared` and
/// `match_pair_for_boxes`: per-pair work, then the box filter).
struct PerPair<'a>(&'a dyn Matcher);

impl Matcher for PerPair<'_> {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn fingerprint(&self) -> String {
        self.0.fingerprint()
    }
    fn grayscale(&self) -> Grayscale {
        self.0.grayscale()
    }
    fn match_pair(&self, a: &MatcherImage, b: &MatcherImage, masks: Option<(&Mask, &Mask)>) -> Result<Vec<Correspondence>, MatchError> {
        self.0.match_pair(a, b, masks)
    }
}

/// Prepared views, but full mutual nearest neighbours before the box filter.
struct SharedFullMnn<'a>(&'a XFeat);

impl Matcher for SharedFullMnn<'_> {
    fn name(&self) -> &str {
        self.0.name()
    }
    fn fingerprint(&self) -> String {
        self.0.fingerprint()
    }
    fn grayscale(&self) -> Grayscale {
        self.0.grayscale()
    }
    fn match_pair(&self, a: &MatcherImage, b: &MatcherImage, masks: Option<(&Mask, &Mask)>) -> Result<Vec<Correspondence>, MatchError> {
        self.0.match_pair(a, b, masks)
    }
    fn prepare(&self, image: MatcherImage) -> Result<mvassoc_correspondence::PreparedView, MatchError> {
        self.0.prepare(image)
    }
    fn match_prepared(
        &self,
        a: &mvassoc_correspondence::PreparedView,
        b: &mvassoc_correspondence::PreparedView,
        masks: Option<(&Mask, &Mask)>,
        boxes: Option<BoxesAB>,
    ) -> Result<Vec<Correspondence>, MatchError> {
        let all = self.0.match_prepared(a, b, masks, None)?;
        Ok(match boxes {
            Some(bx) => filter_for_boxes(all, bx),
            None => all,
        })
    }
}

/// The previous mutual nearest neighbours: the whole similarity matrix by candle's matmul,
/// then its row and column arg-maxes (first index on ties).
fn mnn_matrix(f0: &[f32], n0: usize, f1: &[f32], n1: usize, min_sim: f32) -> Vec<(usize, usize, f32)> {
    let a = Tensor::from_slice(f0, (n0, 64), &Device::Cpu).unwrap();
    let b = Tensor::from_slice(f1, (n1, 64), &Device::Cpu).unwrap();
    let sim = a.matmul(&b.t().unwrap()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let mut m12 = vec![(0usize, f32::NEG_INFINITY); n0];
    let mut m21 = vec![(0usize, f32::NEG_INFINITY); n1];
    for i in 0..n0 {
        for j in 0..n1 {
            let v = sim[i * n1 + j];
            if v > m12[i].1 {
                m12[i] = (j, v);
            }
            if v > m21[j].1 {
                m21[j] = (i, v);
            }
        }
    }
    (0..n0).filter(|&i| m21[m12[i].0].0 == i && m12[i].1 > min_sim).map(|i| (i, m12[i].0, m12[i].1)).collect()
}

fn main() {
    let frames: usize = std::env::var("MVASSOC_BENCH_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(3);
    let Some(w) = mvassoc_matchers::weights::cached_xfeat(None) else {
        eprintln!("no cached XFeat weights: run `mvassoc models fetch xfeat` first");
        return;
    };
    let xfeat = XFeat::load(&w, XFeatConfig::with_mode(XFeatMode::Sparse), &Device::Cpu).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut cfg = mvassoc_synth::SynthConfig::new(&root, frames);
    cfg.seed = 7;
    eprintln!("rendering {frames} frames x 7 views at {} (once) ...", cfg.size);
    mvassoc_synth::render_dataset(&cfg, |_, _| {}).unwrap();
    let ds = Dataset::open(&root, None).unwrap();
    let size = ImageSize::new(1280, 720);
    let cams: Vec<CameraIndex> = (0..ds.num_cameras()).map(CameraIndex).collect();
    let pairs: Vec<PairGeometry> =
        overlapping_pairs(&ds, &cams).into_iter().map(|(a, b)| PairGeometry::new(&ds, a, b, size, 100.0).unwrap()).collect();
    let fids = ds.frames.clone();
    let ann: Vec<_> = fids.iter().map(|&f| ds.annotations(f).unwrap()).collect();
    let opts = MatchingOptions { size, cache: None, remote: None };
    let run = |m: &dyn Matcher| -> (f64, PairCorrespondences) {
        let t = Instant::now();
        let (c, _) = match_all(&ds, &pairs, &fids, Some(&ann), m, &opts, &ProgressBar::hidden()).unwrap();
        (t.elapsed().as_secs_f64(), c)
    };
    let _ = run(&xfeat); // warm-up (page cache, allocator)
    let pf = frames as f64;
    let per_400 = |s: f64| s / pf * 400.0 / 60.0;
    let cpu0 = timing::cpu_time();
    let (t_pair, c_pair) = run(&PerPair(&xfeat));
    let cpu_pair = timing::cpu_time() - cpu0;
    let cpu0 = timing::cpu_time();
    let (t_shared, c_shared) = run(&SharedFullMnn(&xfeat));
    let cpu_shared = timing::cpu_time() - cpu0;
    let cpu0 = timing::cpu_time();
    let (t_now, c_now) = run(&xfeat);
    let cpu_now = timing::cpu_time() - cpu0;
    assert!(c_pair == c_shared && c_shared == c_now, "the three ways gave different correspondences");
    let n: usize = c_now.iter().flatten().map(Vec::len).sum();
    println!("{} pairs x {frames} frames, {n} correspondences with box mass (identical in the three runs)", pairs.len());
    for (label, t, cpu) in
        [("per_pair", t_pair, cpu_pair), ("shared_views", t_shared, cpu_shared), ("shared_views_box_mnn", t_now, cpu_now)]
    {
        println!(
            "{label:22} {:7.2} s/frame wall, {:6.2} s/frame cpu; 400 frames: {:5.1} min; x{:.2} of per_pair",
            t / pf,
            cpu / pf,
            per_400(t),
            t / t_pair
        );
    }

    // The mutual-nearest-neighbour step alone, pair (1,7) of the first frame, as matched above.
    let g = pairs.iter().find(|g| (g.a.0, g.b.0) == (0, 6)).unwrap_or(&pairs[0]);
    let f = fids[0];
    let view = |c: CameraIndex| xfeat.input(&load_view(&ds, c, f, size).unwrap().rgb);
    let (ia, ib) = (view(g.a), view(g.b));
    let (ma, mb) = g.masks();
    let fa = xfeat.detect_and_compute(&ia, 4096, Some(ma)).unwrap();
    let fb = xfeat.detect_and_compute(&ib, 4096, Some(mb)).unwrap();
    let resize = mvassoc_geometry::Resize::new(ds.description.native_size, size);
    let (ba, bb) = (boxes_at(&ann[0], g.a, &resize).0, boxes_at(&ann[0], g.b, &resize).0);
    let keep0: Vec<bool> = fa.keypoints.iter().map(|&p| in_any_box(p, &ba)).collect();
    let keep1: Vec<bool> = fb.keypoints.iter().map(|&p| in_any_box(p, &bb)).collect();
    let (n0, n1) = (fa.keypoints.len(), fb.keypoints.len());
    println!(
        "\nmutual nearest neighbours, pair ({}) frame {f}: {n0} x {n1} keypoints in the masks, {} + {} in boxes",
        g.label(),
        keep0.iter().filter(|&&k| k).count(),
        keep1.iter().filter(|&&k| k).count()
    );
    let want = mnn_matrix(&fa.descriptors, n0, &fb.descriptors, n1, 0.82);
    assert_eq!(mnn::mutual_nn(&fa.descriptors, n0, &fb.descriptors, n1, 0.82), want);
    let kept: Vec<_> = want.iter().copied().filter(|&(i, j, _)| keep0[i] || keep1[j]).collect();
    assert_eq!(mnn::mutual_nn_kept(&fa.descriptors, n0, &keep0, &fb.descriptors, n1, &keep1, 0.82), kept);
    timing::time("mnn_matrix_then_argmax (previous)", 10, || mnn_matrix(&fa.descriptors, n0, &fb.descriptors, n1, 0.82).len());
    timing::time("mnn_fused", 10, || mnn::mutual_nn(&fa.descriptors, n0, &fb.descriptors, n1, 0.82).len());
    timing::time("mnn_box_restricted", 10, || mnn::mutual_nn_kept(&fa.descriptors, n0, &keep0, &fb.descriptors, n1, &keep1, 0.82).len());
    let fa = xfeat.detect_and_compute(&ia, 4096, None).unwrap();
    let fb = xfeat.detect_and_compute(&ib, 4096, None).unwrap();
    let (n0, n1) = (fa.keypoints.len(), fb.keypoints.len());
    println!("without masks: {n0} x {n1}");
    timing::time("mnn_matrix_then_argmax (previous), no masks", 10, || mnn_matrix(&fa.descriptors, n0, &fb.descriptors, n1, 0.82).len());
    timing::time("mnn_fused, no masks", 10, || mnn::mutual_nn(&fa.descriptors, n0, &fb.descriptors, n1, 0.82).len());
}
