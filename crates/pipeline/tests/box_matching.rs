//! Given the annotations, the matching stage keeps only the correspondences that can carry box
//! mass (pa in a box of view a or pb in a box of view b): the box masses M4/M5 read are the
//! same as from every correspondence, and the box-restricted entries are cached on their own.

use indicatif::ProgressBar;
use mvassoc_datasets::{CameraIndex, Dataset};
use mvassoc_geometry::{ImageSize, Resize};
use mvassoc_correspondence::{Correspondence, Grayscale, MatchError, Mask, Matcher, MatcherImage};
use mvassoc_pipeline::cache::CorrespondenceCache;
use mvassoc_pipeline::matching::{match_all, MatchingOptions};
use mvassoc_pipeline::method::PreparedPair;
use mvassoc_pipeline::pair::PairGeometry;
use mvassoc_pipeline::views::boxes_at;

/// A dense grid of correspondences over image a, each sent to an arbitrary point of image b.
struct Grid;

impl Matcher for Grid {
    fn name(&self) -> &str {
        "grid"
    }
    fn fingerprint(&self) -> String {
        "grid-v1".into()
    }
    fn grayscale(&self) -> Grayscale {
        Grayscale::Luma8
    }
    fn match_pair(&self, a: &MatcherImage, _b: &MatcherImage, _m: Option<(&Mask, &Mask)>) -> Result<Vec<Correspondence>, MatchError> {
        let (w, h) = (a.width() as f32, a.height() as f32);
        let mut v = vec![];
        for y in (0..a.height()).step_by(3) {
            for x in (0..a.width()).step_by(3) {
                let (x, y) = (x as f32, y as f32);
                let pb = [(w - 1.0 - x * 0.8).max(0.0), (y * 1.1 + 2.0).min(h - 1.0)];
                v.push(Correspondence { pa: [x, y], pb, confidence: 0.5 + (x + y) % 7.0 / 20.0 });
            }
        }
        Ok(v)
    }
}

#[test]
fn box_restricted_matching_keeps_every_correspondence_with_mass() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("ds");
    let mut cfg = mvassoc_synth::SynthConfig::new(root.clone(), 3);
    cfg.size = ImageSize::new(320, 180);
    cfg.people = 8;
    mvassoc_synth::render_dataset(&cfg, |_, _| {}).unwrap();
    let ds = Dataset::open(&root, None).unwrap();
    let size = ImageSize::new(320, 180);
    let pairs: Vec<PairGeometry> = [(0, 3), (0, 6)]
        .iter()
        .map(|&(a, b)| PairGeometry::new(&ds, CameraIndex(a), CameraIndex(b), size, 0.0).unwrap())
        .collect();
    let frames = ds.frames.clone();
    let ann: Vec<_> = frames.iter().map(|&f| ds.annotations(f).unwrap()).collect();
    let opts = MatchingOptions { size, cache: Some(CorrespondenceCache::new(tmp.path().join("cache"))), remote: None };
    let pb = ProgressBar::hidden();
    let (all, _) = match_all(&ds, &pairs, &frames, None, &Grid, &opts, &pb).unwrap();
    let (boxed, s1) = match_all(&ds, &pairs, &frames, Some(&ann), &Grid, &opts, &pb).unwrap();
    assert_eq!((s1.computed, s1.reused), (6, 0), "box-restricted entries have their own keys");
    let (again, s2) = match_all(&ds, &pairs, &frames, Some(&ann), &Grid, &opts, &pb).unwrap();
    assert_eq!((s2.computed, s2.reused), (0, 6));
    assert_eq!(again, boxed);
    let resize = Resize::new(ds.description.native_size, size);
    let (mut kept, mut total) = (0, 0);
    for (k, g) in pairs.iter().enumerate() {
        for (t, a) in ann.iter().enumerate() {
            let (ba, _) = boxes_at(a, g.a, &resize);
            let (bb, _) = boxes_at(a, g.b, &resize);
            let has_mass = |c: &Correspondence| {
                ba.iter().any(|b| b.contains(c.pa[0] as f64, c.pa[1] as f64))
                    || bb.iter().any(|b| b.contains(c.pb[0] as f64, c.pb[1] as f64))
            };
            let full = &all[k][t];
            let part = &boxed[k][t];
            // the kept ones in their order, and every correspondence with mass among them
            assert!(part.iter().all(|c| full.contains(c)));
            assert_eq!(full.iter().filter(|c| has_mass(c)).count(), part.iter().filter(|c| has_mass(c)).count());
            kept += part.len();
            total += full.len();
        }
        let p_all = PreparedPair::new(&ds.description, g, &ann, Some(&all[k]), &Default::default()).unwrap();
        let p_box = PreparedPair::new(&ds.description, g, &ann, Some(&boxed[k]), &Default::default()).unwrap();
        assert_eq!(p_all.matches, p_box.matches, "pair {k}: the box masses differ");
        assert!(p_all.matches.iter().any(|m| !m.box_a.is_empty()), "the test needs matches in boxes");
    }
    eprintln!("kept {kept} of {total} correspondences");
    assert!(kept < total, "people do not fill the views: most correspondences carry no mass");
}
