//! The interactive viewer of an association run (`viewer.html`): a frame
//! slider with play/pause, every view (reduced images) with its boxes
//! coloured and labelled by global id, the bird's-eye map with the cameras,
//! their fields of view and the tracks, an identity highlighted everywhere
//! on a click, the ground truth as green/red links per camera pair, a pair
//! filter and the arrow keys for frames.
//!
//! The page is static: `viewer.html` (its script and style inline),
//! `viewer_data.js` (the run's data as one `window.MVASSOC_VIEWER = {...}`
//! assignment: a `<script src>` loads from `file://`, where `fetch` of a JSON
//! file is refused) and `viewer_frames/C<n>/<frame>.jpg`. Nothing is fetched
//! from the network.

use anyhow::{Context, Result};
use mvassoc_datasets::identities::Identities;
use mvassoc_datasets::io::{create_dir_all, write_atomic};
use mvassoc_datasets::{CameraIndex, Dataset, FrameId};
use mvassoc_geometry::PixelBox;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

/// The page, its script and its style (one file: nothing else to copy).
const PAGE: &str = include_str!("assets/viewer.html");
const SCRIPT: &str = include_str!("assets/viewer.js");
const STYLE: &str = include_str!("assets/viewer.css");

/// The viewer's file names inside its folder.
pub const VIEWER_HTML: &str = "viewer.html";
/// The data the page reads.
pub const VIEWER_DATA: &str = "viewer_data.js";
/// The reduced images' folder.
pub const VIEWER_FRAMES: &str = "viewer_frames";

/// How the viewer is built.
#[derive(Clone, Debug)]
pub struct ViewerOptions {
    /// The page's title.
    pub title: String,
    /// Width of the reduced images in pixels (their height keeps the aspect).
    pub image_width: u32,
    /// JPEG quality of the reduced images (1-100).
    pub jpeg_quality: u8,
    /// The line under the title: what was run.
    pub subtitle: String,
    /// Warnings the page shows under it (what is missing).
    pub notes: Vec<String>,
    /// The run's headline numbers, shown beside the title: `metrics.json` as read.
    pub metrics: Option<serde_json::Value>,
}

impl Default for ViewerOptions {
    fn default() -> Self {
        Self { title: "mvassoc viewer".into(), subtitle: String::new(), image_width: 640, jpeg_quality: 80, notes: Vec::new(), metrics: None }
    }
}

/// Everything the page shows, as `viewer_data.js` holds it. Cameras are
/// 1-based numbers (as strings where they are keys), boxes native pixels
/// exactly as identities.json has them, ground points in the dataset's
/// world unit.
#[derive(Clone, Debug, Serialize)]
pub struct ViewerData {
    pub title: String,
    pub method: String,
    /// What was run.
    pub subtitle: String,
    /// Warnings shown under the title.
    pub notes: Vec<String>,
    /// The world unit of the map (`cm`, `m`).
    pub unit: String,
    /// The views' native size `[width, height]`.
    pub image_size: [u32; 2],
    /// Whether `viewer_frames/` holds the views' images (else blank views).
    pub images: bool,
    /// Whether each box carries the annotated person it is (else no ground truth toggle).
    pub truth: bool,
    pub cameras: Vec<ViewCamera>,
    /// The ground grid `[xmin, xmax, ymin, ymax]`, when the dataset is known.
    pub grid: Option<[f64; 4]>,
    /// The camera pairs in which some identity has a box in both views: the pair filter's choices.
    pub pairs: Vec<[usize; 2]>,
    pub single_view_ids: Vec<u64>,
    pub frames: Vec<ViewFrame>,
    /// Headline numbers: pooled F1, IPAA (all views right), IDF1, ID switches (from metrics.json).
    pub metrics: Option<serde_json::Value>,
}

/// One camera on the map.
#[derive(Clone, Debug, Serialize)]
pub struct ViewCamera {
    pub number: usize,
    /// The camera centre on the ground, when the calibration is known.
    pub centre: Option<[f64; 2]>,
    /// The field of view on the ground (empty without calibration).
    pub footprint: Vec<[f64; 2]>,
}

/// One frame.
#[derive(Clone, Debug, Serialize)]
pub struct ViewFrame {
    pub frame: u32,
    /// Image of each camera, relative to the page (absent without images).
    pub images: BTreeMap<String, String>,
    pub people: Vec<ViewPerson>,
}

/// One identity in one frame.
#[derive(Clone, Debug, Serialize)]
pub struct ViewPerson {
    pub id: u64,
    pub ground: Option<[f64; 2]>,
    /// By camera: the box and the annotated person it is.
    pub boxes: BTreeMap<String, ViewBox>,
}

/// One box: `[xmin, ymin, xmax, ymax]` and the annotated person it is
/// (IoU ≥ 0.5, one-to-one; `None`: no person, a false alarm, or no truth).
#[derive(Clone, Debug, Serialize)]
pub struct ViewBox {
    pub b: [f64; 4],
    pub truth: Option<i64>,
}

/// What [`build_viewer`] wrote.
#[derive(Clone, Debug, Serialize)]
pub struct ViewerSummary {
    pub page: PathBuf,
    pub frames: usize,
    pub boxes: usize,
    pub images: usize,
    pub truth: bool,
    /// Bytes written (page, data, images).
    pub bytes: u64,
    pub notes: Vec<String>,
}

/// The viewer's data for `ids`, with the cameras, grid and ground truth of
/// `dataset` when given. `images` says, per (1-based camera, frame), the
/// page-relative image name (absent: a blank view).
pub fn viewer_data(ids: &Identities, dataset: Option<&Dataset>, images: &HashMap<(usize, u32), String>, opts: &ViewerOptions) -> Result<ViewerData> {
    let mut notes = opts.notes.clone();
    let grid = dataset.map(|d| d.description.grid_extent());
    // Rays that miss the ground are cut well beyond the grid.
    let far = grid.map_or(0.0, |(x0, x1, y0, y1)| 1.5 * (x1 - x0).max(y1 - y0));
    let cameras: Vec<ViewCamera> = ids
        .cameras
        .iter()
        .map(|&n| {
            let cam = dataset.and_then(|d| d.cameras.get(n - 1));
            ViewCamera {
                number: n,
                centre: cam.map(|c| [c.centre().x, c.centre().y]),
                footprint: cam.map(|c| c.ground_footprint(far).into_iter().map(|(x, y)| [x, y]).collect()).unwrap_or_default(),
            }
        })
        .collect();
    if let Some(ds) = dataset {
        if let Some(&n) = ids.cameras.iter().find(|&&n| n == 0 || n > ds.num_cameras()) {
            anyhow::bail!("the run's camera {n} is not a camera of the dataset {} ({} cameras)", ds.root.display(), ds.num_cameras());
        }
    }
    // Ground truth: each box against the frame's annotations in its view.
    let truth_of = |frame: u32| -> Result<Option<mvassoc_datasets::FrameAnnotations>> {
        match dataset {
            Some(ds) if ds.has_annotations && ds.annotation_path(FrameId(frame)).is_file() => Ok(Some(ds.annotations(FrameId(frame))?)),
            _ => Ok(None),
        }
    };
    let mut truth_frames = 0usize;
    let mut frames = Vec::with_capacity(ids.frames.len());
    for f in &ids.frames {
        let ann = truth_of(f.frame)?;
        truth_frames += ann.is_some() as usize;
        let mut truth: HashMap<(u64, String), i64> = HashMap::new();
        if let Some(ann) = &ann {
            for &n in &ids.cameras {
                let key = n.to_string();
                let gt = ann.boxes_in(CameraIndex(n - 1));
                let gt_boxes: Vec<PixelBox> = gt.iter().map(|x| x.1).collect();
                let owners: Vec<(u64, PixelBox)> = f
                    .people
                    .iter()
                    .filter_map(|p| p.boxes.get(&key).map(|b| (p.id, PixelBox { xmin: b[0], ymin: b[1], xmax: b[2], ymax: b[3] })))
                    .collect();
                let dets: Vec<PixelBox> = owners.iter().map(|x| x.1).collect();
                for (k, m) in mvassoc_assoc::detection::match_to_ground_truth(&gt_boxes, &dets, mvassoc_assoc::detection::MIN_IOU).into_iter().enumerate() {
                    if let Some(g) = m {
                        truth.insert((owners[k].0, key.clone()), ann.persons[gt[g].0].person_id);
                    }
                }
            }
        }
        let mut frame_images = BTreeMap::new();
        for &n in &ids.cameras {
            if let Some(name) = images.get(&(n, f.frame)) {
                frame_images.insert(n.to_string(), name.clone());
            }
        }
        let people = f
            .people
            .iter()
            .map(|p| ViewPerson {
                id: p.id,
                ground: p.ground,
                boxes: p.boxes.iter().map(|(k, b)| (k.clone(), ViewBox { b: *b, truth: truth.get(&(p.id, k.clone())).copied() })).collect(),
            })
            .collect();
        frames.push(ViewFrame { frame: f.frame, images: frame_images, people });
    }
    let has_truth = truth_frames == ids.frames.len() && !ids.frames.is_empty();
    if !has_truth {
        notes.push(match dataset {
            None => "No ground truth: the dataset is not known.".to_string(),
            Some(ds) if !ds.has_annotations => format!("No ground truth: {} has no annotations.", ds.root.display()),
            Some(_) => format!("No ground truth: {} of the {} frames have annotations.", truth_frames, ids.frames.len()),
        });
        for f in &mut frames {
            for p in &mut f.people {
                for b in p.boxes.values_mut() {
                    b.truth = None;
                }
            }
        }
    }
    let mut pairs: BTreeSet<[usize; 2]> = BTreeSet::new();
    for p in ids.frames.iter().flat_map(|f| &f.people) {
        let cams: Vec<usize> = p.boxes.keys().filter_map(|k| k.parse().ok()).collect();
        for (i, &a) in cams.iter().enumerate() {
            for &b in &cams[i + 1..] {
                pairs.insert([a.min(b), a.max(b)]);
            }
        }
    }
    let native = match dataset {
        Some(ds) => [ds.description.native_size.width, ds.description.native_size.height],
        None => size_from_boxes(ids),
    };
    let unit = dataset.map_or("world unit", |d| d.description.unit_name());
    Ok(ViewerData {
        title: opts.title.clone(),
        method: ids.method.clone(),
        subtitle: opts.subtitle.clone(),
        notes,
        unit: unit.into(),
        image_size: native,
        images: !images.is_empty(),
        truth: has_truth,
        cameras,
        grid: grid.map(|(x0, x1, y0, y1)| [x0, x1, y0, y1]),
        pairs: pairs.into_iter().collect(),
        single_view_ids: ids.single_view_ids.clone(),
        frames,
        metrics: opts.metrics.as_ref().map(headline),
    })
}

/// Without a dataset, the views' size: 1920 x 1080 unless a box reaches
/// beyond it (then the boxes' extent, rounded up to 10 pixels).
fn size_from_boxes(ids: &Identities) -> [u32; 2] {
    let (mut w, mut h) = (1920.0f64, 1080.0f64);
    for b in ids.frames.iter().flat_map(|f| &f.people).flat_map(|p| p.boxes.values()) {
        w = w.max(b[2]);
        h = h.max(b[3]);
    }
    [((w / 10.0).ceil() * 10.0) as u32, ((h / 10.0).ceil() * 10.0) as u32]
}

/// The headline numbers of a metrics.json (fields absent in other files are left out).
fn headline(m: &serde_json::Value) -> serde_json::Value {
    let get = |p: &str| m.pointer(p).cloned().unwrap_or(serde_json::Value::Null);
    serde_json::json!({
        "frames": get("/frames"),
        "pooled_f1": get("/multiview/pooled/f1"),
        "ipaa_100": get("/multiview/ipaa/ipaa_100"),
        "idf1": get("/idf1"),
        "id_switches": get("/id_switches"),
        "detector_f1": get("/detector_pooled/f1"),
    })
}

/// Builds the viewer of `ids` into `out`: reduced images of every view and
/// frame (when `dataset` has images), `viewer_data.js` and `viewer.html`,
/// each written whole (the page last, so a page on disk always has its data).
/// `progress` is called once per image written.
pub fn build_viewer(ids: &Identities, dataset: Option<&Dataset>, opts: &ViewerOptions, out: &Path, progress: &(dyn Fn() + Sync)) -> Result<ViewerSummary> {
    anyhow::ensure!(opts.image_width >= 16, "the viewer's image width {} is below 16 pixels", opts.image_width);
    anyhow::ensure!((1..=100).contains(&opts.jpeg_quality), "JPEG quality {} is not in 1-100", opts.jpeg_quality);
    create_dir_all(out)?;
    let mut notes = Vec::new();
    let with_images = match dataset {
        Some(ds) if ds.has_images => true,
        Some(ds) => {
            notes.push(format!("The views are blank: {} has no images (Image_subsets/).", ds.root.display()));
            false
        }
        None => {
            notes.push("The views are blank: the run's dataset is not known (no run.json, no --dataset).".to_string());
            false
        }
    };
    let mut jobs: Vec<(usize, u32, String)> = Vec::new();
    if with_images {
        for f in &ids.frames {
            for &n in &ids.cameras {
                jobs.push((n, f.frame, format!("{VIEWER_FRAMES}/C{n}/{:08}.jpg", f.frame)));
            }
        }
    }
    let bytes_images: u64 = match dataset {
        Some(ds) if with_images => jobs
            .par_iter()
            .map(|(n, frame, name)| -> Result<u64> {
                let img = ds.load_image(CameraIndex(n - 1), FrameId(*frame))?;
                let w = opts.image_width.min(img.width());
                let h = ((w as f64) * img.height() as f64 / img.width() as f64).round().max(1.0) as u32;
                let small = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
                let mut buf = Vec::new();
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, opts.jpeg_quality)
                    .encode_image(&small)
                    .with_context(|| format!("encoding the reduced image of camera {n}, frame {frame}"))?;
                let path = out.join(name);
                create_dir_all(path.parent().expect("an image name has a folder"))?;
                write_atomic(&path, &buf)?;
                progress();
                Ok(buf.len() as u64)
            })
            .collect::<Result<Vec<u64>>>()?
            .into_iter()
            .sum(),
        _ => 0,
    };
    let images: HashMap<(usize, u32), String> = jobs.into_iter().map(|(n, f, name)| ((n, f), name)).collect();
    let mut o = opts.clone();
    o.notes.extend(notes);
    let data = viewer_data(ids, dataset, &images, &o)?;
    // `</` never appears inside the script: a box or a note cannot end it early.
    let js = format!("window.MVASSOC_VIEWER = {};\n", serde_json::to_string(&data)?.replace("</", "<\\/"));
    write_atomic(&out.join(VIEWER_DATA), js.as_bytes())?;
    let page = PAGE.replace("{{TITLE}}", &crate::html::esc(&data.title)).replace("/*{{STYLE}}*/", STYLE).replace("/*{{SCRIPT}}*/", SCRIPT);
    let page_path = out.join(VIEWER_HTML);
    write_atomic(&page_path, page.as_bytes())?;
    Ok(ViewerSummary {
        page: page_path,
        frames: data.frames.len(),
        boxes: data.frames.iter().flat_map(|f| &f.people).map(|p| p.boxes.len()).sum(),
        images: images.len(),
        truth: data.truth,
        bytes: bytes_images + js.len() as u64 + page.len() as u64,
        notes: data.notes,
    })
}
