//! The matching stage hands each matcher its own conversion of the colour view
//! (`Matcher::input`, docs/METHOD.md §1.4), and that conversion is part of the cache key
//! (§7.4): an entry made from another conversion is never reused.

use indicatif::ProgressBar;
use mvassoc_correspondence::{BoxesAB, Correspondence, Grayscale, MatchError, Mask, Matcher, MatcherImage, PreparedView};
use mvassoc_datasets::{CameraIndex, Dataset};
use mvassoc_geometry::ImageSize;
use mvassoc_pipeline::cache::CorrespondenceCache;
use mvassoc_pipeline::matching::{match_all, MatchingOptions};
use mvassoc_pipeline::pair::PairGeometry;
use mvassoc_pipeline::views::load_view;

const SIZE: ImageSize = ImageSize { width: 320, height: 180 };

/// One correspondence whose confidence is the sum of image a's values: it tells which
/// input the matcher was given. The fingerprint does not name the conversion.
struct Probe(Grayscale);

impl Matcher for Probe {
    fn name(&self) -> &str {
        "probe"
    }
    fn fingerprint(&self) -> String {
        "probe-v1".into()
    }
    fn grayscale(&self) -> Grayscale {
        self.0
    }
    fn match_pair(&self, a: &MatcherImage, _b: &MatcherImage, _m: Option<(&Mask, &Mask)>) -> Result<Vec<Correspondence>, MatchError> {
        let sum: f64 = a.as_slice().iter().map(|&v| f64::from(v)).sum();
        Ok(vec![Correspondence { pa: [1.0, 2.0], pb: [3.0, 4.0], confidence: sum as f32 }])
    }
}

#[test]
fn each_matcher_gets_its_conversion_and_the_cache_keeps_them_apart() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("ds");
    let mut cfg = mvassoc_synth::SynthConfig::new(root.clone(), 1);
    cfg.size = SIZE;
    cfg.people = 6;
    mvassoc_synth::render_dataset(&cfg, |_, _| {}).unwrap();
    let ds = Dataset::open(&root, None).unwrap();
    let pairs = vec![PairGeometry::new(&ds, CameraIndex(0), CameraIndex(3), SIZE, 0.0).unwrap()];
    let frames = ds.frames.clone();
    let opts = MatchingOptions { size: SIZE, cache: Some(CorrespondenceCache::new(tmp.path().join("cache"))), remote: None };
    let pb = ProgressBar::hidden();
    let rgb = load_view(&ds, CameraIndex(0), frames[0], SIZE).unwrap().rgb;
    let mut seen = vec![];
    for g in [Grayscale::Luma8, Grayscale::MeanRgb, Grayscale::Kornia] {
        let (c, s) = match_all(&ds, &pairs, &frames, None, &Probe(g), &opts, &pb).unwrap();
        assert_eq!((s.computed, s.reused), (1, 0), "{g}: computed, not taken from another conversion's entry");
        let want: f64 = g.convert(&rgb).as_slice().iter().map(|&v| f64::from(v)).sum();
        assert_eq!(c[0][0][0].confidence, want as f32, "{g}: the matcher read its own conversion of the view");
        let (again, s) = match_all(&ds, &pairs, &frames, None, &Probe(g), &opts, &pb).unwrap();
        assert_eq!((s.computed, s.reused), (0, 1), "{g}: its own entry is reused");
        assert_eq!(again, c);
        seen.push(c[0][0][0].confidence);
    }
    // the synthetic views are coloured: the three conversions differ
    assert!(seen[0] != seen[1] && seen[1] != seen[2] && seen[0] != seen[2], "{seen:?}");
}

/// A matcher whose per-view work is counted: `prepare` stores the view's sum, `match_prepared`
/// reports the two sums it was handed.
struct Counting {
    prepared: std::sync::atomic::AtomicUsize,
}

impl Matcher for Counting {
    fn name(&self) -> &str {
        "counting"
    }
    fn fingerprint(&self) -> String {
        "counting-v1".into()
    }
    fn grayscale(&self) -> Grayscale {
        Grayscale::MeanRgb
    }
    fn match_pair(&self, _a: &MatcherImage, _b: &MatcherImage, _m: Option<(&Mask, &Mask)>) -> Result<Vec<Correspondence>, MatchError> {
        Err(MatchError::Model("the stage must use the prepared views".into()))
    }
    fn prepare(&self, image: MatcherImage) -> Result<PreparedView, MatchError> {
        self.prepared.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let sum: f64 = image.as_slice().iter().map(|&v| f64::from(v)).sum();
        Ok(PreparedView::with_features(image, sum))
    }
    fn match_prepared(&self, a: &PreparedView, b: &PreparedView, _masks: Option<(&Mask, &Mask)>, _boxes: Option<BoxesAB>) -> Result<Vec<Correspondence>, MatchError> {
        let (sa, sb) = (*a.features::<f64>().unwrap(), *b.features::<f64>().unwrap());
        Ok(vec![Correspondence { pa: [sa as f32, 0.0], pb: [sb as f32, 0.0], confidence: 0.5 }])
    }
}

/// Each view of a frame is prepared once and handed to every pair it belongs to.
#[test]
fn each_view_is_prepared_once_per_frame_for_all_its_pairs() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("ds");
    let mut cfg = mvassoc_synth::SynthConfig::new(root.clone(), 2);
    cfg.size = SIZE;
    cfg.people = 6;
    mvassoc_synth::render_dataset(&cfg, |_, _| {}).unwrap();
    let ds = Dataset::open(&root, None).unwrap();
    let cams = [CameraIndex(0), CameraIndex(3), CameraIndex(6)];
    let pairs: Vec<PairGeometry> =
        [(0, 1), (0, 2), (1, 2)].iter().map(|&(i, j)| PairGeometry::new(&ds, cams[i], cams[j], SIZE, 0.0).unwrap()).collect();
    let frames = ds.frames.clone();
    let m = Counting { prepared: Default::default() };
    let (c, s) = match_all(&ds, &pairs, &frames, None, &m, &MatchingOptions { size: SIZE, cache: None, remote: None }, &ProgressBar::hidden()).unwrap();
    assert_eq!(s.computed, 6);
    assert_eq!(m.prepared.into_inner(), 6, "3 views x 2 frames, not 2 per pair");
    let sum = |cam: CameraIndex, f| Grayscale::MeanRgb.convert(&load_view(&ds, cam, f, SIZE).unwrap().rgb).as_slice().iter().map(|&v| f64::from(v)).sum::<f64>() as f32;
    for (k, g) in pairs.iter().enumerate() {
        for (fi, &f) in frames.iter().enumerate() {
            assert_eq!((c[k][fi][0].pa[0], c[k][fi][0].pb[0]), (sum(g.a, f), sum(g.b, f)), "pair {k} frame {f}: its own views");
        }
    }
}
