//! An interrupted matching run loses nothing: entries finished before the
//! interruption are reused, only the rest is computed.

use indicatif::ProgressBar;
use mvassoc_datasets::{CameraIndex, Dataset};
use mvassoc_geometry::ImageSize;
use mvassoc_correspondence::{Correspondence, Grayscale, MatchError, Mask, Matcher, MatcherImage};
use mvassoc_pipeline::cache::CorrespondenceCache;
use mvassoc_pipeline::matching::{match_all, MatchingOptions};
use mvassoc_pipeline::pair::PairGeometry;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Returns one correspondence per call; fails ("interrupted") after `budget` calls.
struct Flaky {
    calls: AtomicUsize,
    budget: usize,
}

impl Matcher for Flaky {
    fn name(&self) -> &str {
        "flaky"
    }
    fn fingerprint(&self) -> String {
        "flaky-v1".into()
    }
    fn grayscale(&self) -> Grayscale {
        Grayscale::Luma8
    }
    fn match_pair(&self, a: &MatcherImage, _b: &MatcherImage, _m: Option<(&Mask, &Mask)>) -> Result<Vec<Correspondence>, MatchError> {
        let n = self.calls.fetch_add(1, Ordering::SeqCst);
        if n >= self.budget {
            return Err(MatchError::Model("interrupted".into()));
        }
        let x = a.get(5, 5) * 255.0;
        Ok(vec![Correspondence { pa: [x, 1.0], pb: [2.0, 3.0], confidence: 0.5 }])
    }
}

#[test]
fn interrupted_run_resumes_without_recomputing() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("ds");
    let mut cfg = mvassoc_synth::SynthConfig::new(root.clone(), 4);
    cfg.size = ImageSize::new(320, 180);
    cfg.people = 5;
    mvassoc_synth::render_dataset(&cfg, |_, _| {}).unwrap();
    let ds = Dataset::open(&root, None).unwrap();
    let size = ImageSize::new(320, 180);
    let pairs = vec![PairGeometry::new(&ds, CameraIndex(0), CameraIndex(3), size, 100.0).unwrap()];
    let opts = MatchingOptions { size, cache: Some(CorrespondenceCache::new(tmp.path().join("cache"))), remote: None };
    let frames = ds.frames.clone();
    assert_eq!(frames.len(), 4);

    // Rayon may run frames in any order; with a budget of 2 exactly two entries land.
    rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| {
        let first = Flaky { calls: AtomicUsize::new(0), budget: 2 };
        let err = match_all(&ds, &pairs, &frames, None, &first, &opts, &ProgressBar::hidden()).unwrap_err();
        assert!(format!("{err:#}").contains("interrupted"), "{err:#}");
    });
    let second = Flaky { calls: AtomicUsize::new(0), budget: usize::MAX };
    let (corrs, stats) = match_all(&ds, &pairs, &frames, None, &second, &opts, &ProgressBar::hidden()).unwrap();
    assert_eq!((stats.reused, stats.computed, stats.invalid), (2, 2, 0), "{stats:?}");
    assert_eq!(second.calls.load(Ordering::SeqCst), 2);
    assert!(corrs[0].iter().all(|c| c.len() == 1));
    // A third run computes nothing.
    let third = Flaky { calls: AtomicUsize::new(0), budget: 0 };
    let (_, stats) = match_all(&ds, &pairs, &frames, None, &third, &opts, &ProgressBar::hidden()).unwrap();
    assert_eq!((stats.reused, stats.computed), (4, 0));
}
