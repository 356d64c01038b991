//! The matching stage as jobs that a worker on any machine can run
//! (docs/METHOD.md §10.6): one job is one frame, its views' images (by the
//! content hash of their files) and the pairs to match with each pair's
//! working-resolution cameras, homography and boxes. A worker runs it with
//! [`run_frame_job`], the same steps the local matching stage takes (each view
//! decoded, resized and prepared once, then every pair matched inside its
//! overlap masks), so a result is a pure function of the job: the same bytes
//! on any machine, and the same as the local run's.
//!
//! The transport (NATS JetStream: `mvassoc worker`, `associate --nats`) is
//! `mvassoc-stream`'s; this module only defines the job and runs it, behind
//! the [`RemoteMatcher`] trait that the matching stage calls.

use crate::pair::PairGeometry;
use anyhow::{Context, Result};
use image::{imageops, RgbImage};
use indicatif::ProgressBar;
use mvassoc_correspondence::{BoxesAB, Correspondence, Matcher};
use mvassoc_datasets::CameraIndex;
use mvassoc_geometry::{Camera, Distortion, Homography, ImageSize, PixelBox};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The job's schema tag.
pub const FRAME_JOB_SCHEMA: &str = "mvassoc.job.match/1";

/// A camera as a job carries it (row-major matrices).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobCamera {
    /// K, row-major.
    pub k: [f64; 9],
    /// R, row-major.
    pub r: [f64; 9],
    /// t.
    pub t: [f64; 3],
    /// `[width, height]` K refers to.
    pub size: [u32; 2],
    /// OpenCV's k1, k2, p1, p2, k3.
    pub distortion: [f64; 5],
}

impl JobCamera {
    /// The job's form of a camera.
    pub fn of(c: &Camera) -> Self {
        let m = |x: &Matrix3<f64>| [x[(0, 0)], x[(0, 1)], x[(0, 2)], x[(1, 0)], x[(1, 1)], x[(1, 2)], x[(2, 0)], x[(2, 1)], x[(2, 2)]];
        Self { k: m(&c.k), r: m(&c.r), t: [c.t.x, c.t.y, c.t.z], size: [c.size.width, c.size.height], distortion: c.distortion.coefficients() }
    }

    /// The camera back (checked as any calibration is).
    pub fn camera(&self) -> Result<Camera> {
        let cam = Camera::new(
            Matrix3::from_row_slice(&self.k),
            Matrix3::from_row_slice(&self.r),
            Vector3::new(self.t[0], self.t[1], self.t[2]),
            ImageSize::new(self.size[0], self.size[1]),
        )?;
        Ok(cam.with_distortion(Distortion::new(self.distortion)?)?)
    }
}

/// One view of the frame: its camera (1-based) and its image file by content.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobView {
    /// 1-based camera number.
    pub camera: usize,
    /// The object's name in the job's store (`sha256/<hex>`).
    pub object: String,
    /// SHA-256 of the image file's bytes, hex.
    pub sha256: String,
}

/// One pair of the frame, at working resolution.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobPair {
    /// 1-based cameras.
    pub a: usize,
    /// 1-based.
    pub b: usize,
    /// View a's camera at working resolution.
    pub cam_a: JobCamera,
    /// View b's.
    pub cam_b: JobCamera,
    /// The paper's homography a → b for the plane (row-major).
    pub h_ab: [f64; 9],
    /// Height of that plane, world units.
    pub plane_height: f64,
    /// The boxes whose correspondences are kept (grown by half a pixel, as
    /// the local stage grows them), `None`: every correspondence.
    pub boxes: Option<[Vec<[f64; 4]>; 2]>,
}

impl JobPair {
    /// The job's form of a pair; `boxes`: the boxes (working resolution,
    /// already grown as [`crate::matching::grown`] grows them) whose
    /// correspondences are kept, `None`: every correspondence.
    pub fn of(g: &PairGeometry, boxes: Option<(&[PixelBox], &[PixelBox])>) -> Self {
        let b = |v: &[PixelBox]| v.iter().map(|b| [b.xmin, b.ymin, b.xmax, b.ymax]).collect::<Vec<_>>();
        Self {
            a: g.a.one_based(),
            b: g.b.one_based(),
            cam_a: JobCamera::of(&g.cam_a),
            cam_b: JobCamera::of(&g.cam_b),
            h_ab: g.h_ab.row_major(),
            plane_height: g.plane_height,
            boxes: boxes.map(|(a, bb)| [b(a), b(bb)]),
        }
    }
}

/// One frame's matching.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameJob {
    /// [`FRAME_JOB_SCHEMA`].
    pub schema: String,
    /// The matcher's fingerprint and input conversion (as the cache keys it).
    pub matcher: String,
    /// The object store holding the images.
    pub store: String,
    /// Working resolution `[width, height]`.
    pub size: [u32; 2],
    /// The frame number (for messages only).
    pub frame: u32,
    /// Every view a pair needs.
    pub views: Vec<JobView>,
    /// The pairs, in the order of the result.
    pub pairs: Vec<JobPair>,
}

impl FrameJob {
    /// The job's bytes: its canonical JSON (what workers receive and hash).
    pub fn to_bytes(&self) -> Vec<u8> {
        serde_json::to_vec(self).expect("a job serialises")
    }
}

/// The content hash of a job's bytes (hex SHA-256): its result's name.
pub fn job_hash(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

fn to_boxes(v: &[[f64; 4]]) -> Vec<PixelBox> {
    v.iter().map(|b| PixelBox { xmin: b[0], ymin: b[1], xmax: b[2], ymax: b[3] }).collect()
}

/// The pairs a worker has set up, by their geometry: the overlap masks are
/// most of a pair's set-up (two back-projections per working pixel) and the
/// same for every frame of a rig, so a worker computes them once.
#[derive(Default)]
pub struct PairCache(std::collections::HashMap<String, std::sync::Arc<PairGeometry>>);

/// Pairs a [`PairCache`] keeps at most (a few rigs' worth) before it starts afresh.
const PAIR_CACHE_LEN: usize = 512;

impl PairCache {
    fn get(&mut self, p: &JobPair) -> Result<std::sync::Arc<PairGeometry>> {
        let key = serde_json::to_string(&(&p.cam_a, &p.cam_b, p.h_ab, p.plane_height, p.a, p.b)).expect("a pair serialises");
        if let Some(g) = self.0.get(&key) {
            return Ok(g.clone());
        }
        let g = PairGeometry::from_parts(
            CameraIndex(p.a - 1),
            CameraIndex(p.b - 1),
            p.cam_a.camera()?,
            p.cam_b.camera()?,
            Homography::from_row_major(p.h_ab),
            p.plane_height,
        )?;
        g.masks();
        if self.0.len() >= PAIR_CACHE_LEN {
            self.0.clear();
        }
        let g = std::sync::Arc::new(g);
        self.0.insert(key, g.clone());
        Ok(g)
    }
}

/// Runs a job: `images` are the decoded native images by 1-based camera.
/// The steps are the local matching stage's (`matching::match_all`).
pub fn run_frame_job(job: &FrameJob, images: &BTreeMap<usize, RgbImage>, matcher: &dyn Matcher, pairs: &mut PairCache) -> Result<Vec<Vec<Correspondence>>> {
    anyhow::ensure!(job.schema == FRAME_JOB_SCHEMA, "job schema '{}' is not {FRAME_JOB_SCHEMA}", job.schema);
    let fingerprint = format!("{};input={}", matcher.fingerprint(), matcher.grayscale().name());
    anyhow::ensure!(job.matcher == fingerprint, "the job needs the matcher '{}', this worker runs '{fingerprint}'", job.matcher);
    let size = ImageSize::new(job.size[0], job.size[1]);
    let mut views = BTreeMap::new();
    for v in &job.views {
        let native = images.get(&v.camera).with_context(|| format!("frame {}: no image for camera {}", job.frame, v.camera))?;
        let rgb = if (native.width(), native.height()) == (size.width, size.height) {
            native.clone()
        } else {
            imageops::resize(native, size.width, size.height, imageops::FilterType::Triangle)
        };
        let view = matcher.prepare(matcher.input(&rgb)).with_context(|| format!("preparing view C{} of frame {}", v.camera, job.frame))?;
        views.insert(v.camera, view);
    }
    job.pairs
        .iter()
        .map(|p| {
            let g = pairs.get(p)?;
            let (va, vb) = (
                views.get(&p.a).with_context(|| format!("pair {},{}: view C{} is not in the job", p.a, p.b, p.a))?,
                views.get(&p.b).with_context(|| format!("pair {},{}: view C{} is not in the job", p.a, p.b, p.b))?,
            );
            let boxes = p.boxes.as_ref().map(|[a, b]| (to_boxes(a), to_boxes(b)));
            let bx = boxes.as_ref().map(|(a, b)| BoxesAB { a, b });
            matcher.match_prepared(va, vb, Some(g.masks()), bx).with_context(|| format!("matching pair ({}) on frame {}", g.label(), job.frame))
        })
        .collect()
}

/// A job with the files its views' objects come from.
pub struct JobFiles {
    /// The job.
    pub job: FrameJob,
    /// Object name → the image file to upload when the store lacks it.
    pub files: Vec<(String, PathBuf)>,
}

/// Runs frame jobs somewhere else (the workers); the matching stage hands
/// it the frames its cache does not have.
pub trait RemoteMatcher: Send + Sync + std::fmt::Debug {
    /// The object store the jobs' images go to.
    fn store(&self) -> String;
    /// Runs every job; the result of each: per pair, its correspondences.
    fn run(&self, jobs: Vec<JobFiles>, progress: &ProgressBar) -> Result<Vec<Vec<Vec<Correspondence>>>>;
}

/// Result bytes: each pair's correspondences, as the cache encodes them
/// (`cache::encode` under the job's hash), each prefixed by its length.
pub fn encode_result(hash: &str, per_pair: &[Vec<Correspondence>]) -> Vec<u8> {
    let key = crate::cache::CacheKey(hash.to_string());
    let mut out = Vec::new();
    for c in per_pair {
        let e = crate::cache::encode(&key, c);
        out.extend_from_slice(&(e.len() as u64).to_le_bytes());
        out.extend_from_slice(&e);
    }
    out
}

/// Reads [`encode_result`]'s bytes back; the error says what is wrong.
pub fn decode_result(hash: &str, bytes: &[u8], pairs: usize) -> Result<Vec<Vec<Correspondence>>, String> {
    let key = crate::cache::CacheKey(hash.to_string());
    let mut out = Vec::with_capacity(pairs);
    let mut rest = bytes;
    for k in 0..pairs {
        let (len, tail) = rest.split_first_chunk::<8>().ok_or_else(|| format!("result {hash}: cut short before pair {k}"))?;
        let len = u64::from_le_bytes(*len) as usize;
        let body = tail.get(..len).ok_or_else(|| format!("result {hash}: pair {k} cut short"))?;
        out.push(crate::cache::decode(body, &key)?);
        rest = &tail[len..];
    }
    if !rest.is_empty() {
        return Err(format!("result {hash}: {} bytes after the last pair", rest.len()));
    }
    Ok(out)
}
