//! The matching stage: correspondences for every (pair, frame), from the
//! cache when a valid entry exists, else computed at working resolution
//! inside the pair's overlap masks (docs/METHOD.md §1.3-§1.4) and stored. Given the
//! frames' annotations, only the correspondences that can carry box mass are
//! kept (and a matcher may skip the work for the others: LoFTR's fine stage, XFeat's
//! similarities). Each view of a frame is prepared once (`Matcher::prepare`) for all the
//! pairs it belongs to.

use crate::cache::{file_stamp, hex, CacheKey, CorrespondenceCache, Lookup};
use crate::pair::PairGeometry;
use crate::remote::{FrameJob, JobFiles, JobPair, JobView, RemoteMatcher, FRAME_JOB_SCHEMA};
use crate::views::{boxes_at, load_view};
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use mvassoc_datasets::{CameraIndex, Dataset, FrameAnnotations, FrameId};
use mvassoc_geometry::{ImageSize, PixelBox, Resize};
use mvassoc_correspondence::{BoxesAB, Correspondence, Matcher, PreparedView};
use rayon::prelude::*;
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};

/// How the matching stage runs.
#[derive(Clone, Debug)]
pub struct MatchingOptions {
    pub size: ImageSize,
    /// `None`: no cache (`--no-cache`).
    pub cache: Option<CorrespondenceCache>,
    /// Workers to hand the frames to instead of matching here
    /// (`associate --nats`; docs/METHOD.md §10.6).
    pub remote: Option<std::sync::Arc<dyn RemoteMatcher>>,
}



/// What the matching stage did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct MatchStats {
    pub computed: usize,
    pub reused: usize,
    /// Entries that existed but were corrupted or foreign, and were recomputed.
    pub invalid: usize,
}

/// Correspondences indexed `[pair][frame]`.
pub type PairCorrespondences = Vec<Vec<Vec<Correspondence>>>;

fn geometry_stamp(g: &PairGeometry, size: ImageSize) -> String {
    // The masks depend on both calibrations, the plane and the working size
    // (the homography is a deterministic function of these).
    let calib = Sha256::digest(format!("{:?}|{:?}", g.cam_a, g.cam_b).as_bytes());
    format!("{size}|h={}|masks=overlap|calib={}", g.plane_height, &hex(&calib)[..16])
}

/// Boxes of view a and of view b of a pair.
type PairBoxes = (Vec<PixelBox>, Vec<PixelBox>);

/// The boxes of both views of a pair at working resolution, grown by half a pixel: a
/// superset of where docs/METHOD.md §1.5 counts a correspondence in a box.
fn pair_boxes(ds: &Dataset, g: &PairGeometry, ann: &FrameAnnotations) -> PairBoxes {
    let resize = Resize::new(ds.description.native_size, g.cam_a.size);
    (grown(&boxes_at(ann, g.a, &resize).0), grown(&boxes_at(ann, g.b, &resize).0))
}

/// Boxes grown by half a pixel on every side: what the matching keeps
/// correspondences in (a superset of where docs/METHOD.md §1.5 counts them).
pub fn grown(boxes: &[PixelBox]) -> Vec<PixelBox> {
    boxes.iter().map(|b| PixelBox { xmin: b.xmin - 0.5, ymin: b.ymin - 0.5, xmax: b.xmax + 0.5, ymax: b.ymax + 0.5 }).collect()
}

/// The cache key of every pair of frame `f`: both images' stamps, the
/// matcher, the pair's geometry and, when given, its boxes.
fn frame_keys(ds: &Dataset, pairs: &[PairGeometry], stamps: &[String], fingerprint: &str, f: FrameId, boxes: &[Option<PairBoxes>]) -> Vec<CacheKey> {
    pairs
        .iter()
        .zip(stamps)
        .zip(boxes)
        .map(|((g, stamp), bx)| {
            let ia = file_stamp(&ds.image_path(g.a, f));
            let ib = file_stamp(&ds.image_path(g.b, f));
            match bx {
                Some((a, b)) => {
                    let h = Sha256::digest(format!("{a:?}|{b:?}").as_bytes());
                    CacheKey::new([&ia, &ib], fingerprint, &format!("{stamp}|boxes={}", &hex(&h)[..16]))
                }
                None => CacheKey::new([&ia, &ib], fingerprint, stamp),
            }
        })
        .collect()
}

/// Matches every pair on every frame. Frames run in parallel; within a
/// frame each needed view is loaded once and shared by its pairs.
/// `annotations` (one per frame, in `frames` order): keep only the
/// correspondences with `pa` in a box of view a or `pb` in a box of view b
/// ([`Matcher::match_pair_for_boxes`]), the only ones M4/M5 count; the boxes
/// are then part of the cache key. `None`: every correspondence.
pub fn match_all(
    ds: &Dataset,
    pairs: &[PairGeometry],
    frames: &[FrameId],
    annotations: Option<&[FrameAnnotations]>,
    matcher: &dyn Matcher,
    opts: &MatchingOptions,
    progress: &ProgressBar,
) -> Result<(PairCorrespondences, MatchStats)> {
    if let Some(a) = annotations {
        anyhow::ensure!(a.len() == frames.len(), "{} annotation frames for {} frames", a.len(), frames.len());
    }
    // The matcher's own fingerprint and the conversion that makes its input from the colour
    // image (docs/METHOD.md §1.4, §7.4).
    let fingerprint = format!("{};input={}", matcher.fingerprint(), matcher.grayscale().name());
    let stamps: Vec<String> = pairs.iter().map(|g| geometry_stamp(g, opts.size)).collect();
    if let Some(remote) = &opts.remote {
        return match_remote(ds, pairs, frames, annotations, remote.as_ref(), opts, &fingerprint, &stamps, progress);
    }
    let (computed, reused, invalid) = (AtomicUsize::new(0), AtomicUsize::new(0), AtomicUsize::new(0));
    let per_frame: Vec<Vec<Vec<Correspondence>>> = frames
        .par_iter()
        .enumerate()
        .map(|(fi, &f)| -> Result<Vec<Vec<Correspondence>>> {
            let boxes: Vec<Option<PairBoxes>> =
                pairs.iter().map(|g| annotations.map(|a| pair_boxes(ds, g, &a[fi]))).collect();
            let keys = frame_keys(ds, pairs, &stamps, &fingerprint, f, &boxes);
            let mut out: Vec<Option<Vec<Correspondence>>> = vec![None; pairs.len()];
            if let Some(cache) = &opts.cache {
                for (k, key) in keys.iter().enumerate() {
                    match cache.get(key) {
                        Lookup::Hit(c) => {
                            out[k] = Some(c);
                            reused.fetch_add(1, Ordering::Relaxed);
                            progress.inc(1);
                        }
                        Lookup::Miss => {}
                        Lookup::Invalid(why) => {
                            progress.println(format!("recomputing an unusable cache entry: {why}"));
                            invalid.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            }
            // The missing entries, each computed under its lock (docs/METHOD.md §7.4): a
            // first pass takes the entries no other process is computing, a second waits
            // for the others' locks and then reads what their holders wrote.
            // each view's matcher input and per-view work (`Matcher::prepare`: XFeat's forward
            // pass and keypoints), made once per frame and shared by its pairs
            let mut views: BTreeMap<CameraIndex, PreparedView> = BTreeMap::new();
            let mut pending: Vec<usize> = (0..pairs.len()).filter(|&k| out[k].is_none()).collect();
            let mut wait = false;
            while !pending.is_empty() {
                let mut deferred = Vec::new();
                for k in pending {
                    let lock = match &opts.cache {
                        None => None,
                        Some(cache) => {
                            let lock = if wait { Some(cache.lock(&keys[k])?) } else { cache.try_lock(&keys[k])? };
                            let Some(lock) = lock else {
                                deferred.push(k);
                                continue;
                            };
                            // Written by another process since the lookup above?
                            if let Lookup::Hit(c) = cache.get(&keys[k]) {
                                lock.release_written();
                                out[k] = Some(c);
                                reused.fetch_add(1, Ordering::Relaxed);
                                progress.inc(1);
                                continue;
                            }
                            Some(lock)
                        }
                    };
                    let g = &pairs[k];
                    for c in [g.a, g.b] {
                        if let std::collections::btree_map::Entry::Vacant(e) = views.entry(c) {
                            let input = matcher.input(&load_view(ds, c, f, opts.size)?.rgb);
                            let view = matcher.prepare(input).with_context(|| format!("preparing view {c} of frame {f}"))?;
                            e.insert(view);
                        }
                    }
                    let (va, vb) = (&views[&g.a], &views[&g.b]);
                    let masks = Some(g.masks());
                    let bx = boxes[k].as_ref().map(|(a, b)| BoxesAB { a, b });
                    let corrs = matcher
                        .match_prepared(va, vb, masks, bx)
                        .with_context(|| format!("matching pair ({}) on frame {f}", g.label()))?;
                    if let Some(cache) = &opts.cache {
                        cache.put(&keys[k], &corrs)?;
                    }
                    if let Some(lock) = lock {
                        lock.release_written();
                    }
                    computed.fetch_add(1, Ordering::Relaxed);
                    progress.inc(1);
                    out[k] = Some(corrs);
                }
                pending = deferred;
                wait = true;
            }
            Ok(out.into_iter().map(Option::unwrap).collect())
        })
        .collect::<Result<_>>()?;
    // Transpose [frame][pair] -> [pair][frame].
    let mut by_pair: PairCorrespondences = vec![Vec::with_capacity(frames.len()); pairs.len()];
    for frame in per_frame {
        for (k, c) in frame.into_iter().enumerate() {
            by_pair[k].push(c);
        }
    }
    let stats = MatchStats {
        computed: computed.into_inner(),
        reused: reused.into_inner(),
        invalid: invalid.into_inner(),
    };
    Ok((by_pair, stats))
}

/// The file's content hash, hex: its object's name in the workers' store.
fn file_sha256(p: &std::path::Path) -> Result<String> {
    let bytes = std::fs::read(p).with_context(|| format!("{}: cannot read the image", p.display()))?;
    Ok(hex(&Sha256::digest(&bytes)))
}

/// [`match_all`] with the frames the cache lacks handed to workers as frame
/// jobs (docs/METHOD.md §10.6); what comes back is cached as if computed here.
#[allow(clippy::too_many_arguments)]
fn match_remote(
    ds: &Dataset,
    pairs: &[PairGeometry],
    frames: &[FrameId],
    annotations: Option<&[FrameAnnotations]>,
    remote: &dyn RemoteMatcher,
    opts: &MatchingOptions,
    fingerprint: &str,
    stamps: &[String],
    progress: &ProgressBar,
) -> Result<(PairCorrespondences, MatchStats)> {
    let mut stats = MatchStats::default();
    let mut out: Vec<Vec<Option<Vec<Correspondence>>>> = vec![vec![None; pairs.len()]; frames.len()];
    let mut keys_of = Vec::with_capacity(frames.len());
    let mut jobs = Vec::new();
    // Per job: (frame index, the pairs it holds).
    let mut holds: Vec<(usize, Vec<usize>)> = Vec::new();
    for (fi, &f) in frames.iter().enumerate() {
        let boxes: Vec<Option<PairBoxes>> = pairs.iter().map(|g| annotations.map(|a| pair_boxes(ds, g, &a[fi]))).collect();
        let keys = frame_keys(ds, pairs, stamps, fingerprint, f, &boxes);
        let mut missing = Vec::new();
        for (k, key) in keys.iter().enumerate() {
            match opts.cache.as_ref().map(|c| c.get(key)) {
                Some(Lookup::Hit(c)) => {
                    out[fi][k] = Some(c);
                    stats.reused += 1;
                    progress.inc(1);
                }
                Some(Lookup::Invalid(why)) => {
                    progress.println(format!("recomputing an unusable cache entry: {why}"));
                    stats.invalid += 1;
                    missing.push(k);
                }
                _ => missing.push(k),
            }
        }
        keys_of.push(keys);
        if missing.is_empty() {
            continue;
        }
        let mut cams: Vec<CameraIndex> = missing.iter().flat_map(|&k| [pairs[k].a, pairs[k].b]).collect();
        cams.sort();
        cams.dedup();
        let mut views = Vec::new();
        let mut files = Vec::new();
        for c in cams {
            let path = ds.image_path(c, f);
            let sha = file_sha256(&path)?;
            let object = format!("sha256/{sha}");
            files.push((object.clone(), path));
            views.push(JobView { camera: c.one_based(), object, sha256: sha });
        }
        let job_pairs = missing.iter().map(|&k| JobPair::of(&pairs[k], boxes[k].as_ref().map(|(a, b)| (a.as_slice(), b.as_slice())))).collect();
        let job = FrameJob {
            schema: FRAME_JOB_SCHEMA.into(),
            matcher: fingerprint.to_string(),
            store: remote.store(),
            size: [opts.size.width, opts.size.height],
            frame: f.0,
            views,
            pairs: job_pairs,
        };
        jobs.push(JobFiles { job, files });
        holds.push((fi, missing));
    }
    if !jobs.is_empty() {
        let results = remote.run(jobs, progress)?;
        for ((fi, ks), per_pair) in holds.into_iter().zip(results) {
            anyhow::ensure!(per_pair.len() == ks.len(), "a worker's result for frame {} has {} pairs, the job {}", frames[fi].0, per_pair.len(), ks.len());
            for (k, c) in ks.into_iter().zip(per_pair) {
                if let Some(cache) = &opts.cache {
                    cache.put(&keys_of[fi][k], &c)?;
                }
                stats.computed += 1;
                out[fi][k] = Some(c);
            }
        }
    }
    let mut by_pair: PairCorrespondences = vec![Vec::with_capacity(frames.len()); pairs.len()];
    for frame in out {
        for (k, c) in frame.into_iter().enumerate() {
            by_pair[k].push(c.expect("every pair of every frame is filled"));
        }
    }
    Ok((by_pair, stats))
}
