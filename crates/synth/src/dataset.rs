//! Writing a whole dataset in the WILDTRACK layout.

use crate::calib::{wildtrack_calibration, wildtrack_cameras, NATIVE_SIZE, NUM_CAMERAS};
use crate::render::{actors_at, render_view, Actor, Photometry, ViewRender};
use crate::scene::{build_human_scene, build_scene, Scene, FRAME_ID_STEP};
use mvassoc_datasets::io::{create_dir_all, write_atomic};
use mvassoc_datasets::SIMULATED_SOURCES_DIR as SOURCES_DIR;
use mvassoc_datasets::{write_annotations, write_extrinsics, write_intrinsics, DatasetDescription, DatasetKind, Person};
use mvassoc_geometry::{perturb_rig, rotation_to_rvec, CalibrationError, Camera, ImageSize, PixelBox, WorldPoint};
use nalgebra::Vector3;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Name of the metadata file written at the dataset root.
pub const METADATA_FILE: &str = "mvassoc-synth.json";

/// Per box of the annotations: `frame,camera,personID,visible_fraction`
/// (camera 1-based; the fraction of the body's pixels that show, occluders
/// and the image border considered).
pub const VISIBILITY_FILE: &str = "visibility.csv";

/// Fraction of a body's pixels that must be visible for it to get a box.
pub const MIN_VISIBLE_FRACTION: f64 = 0.10;

/// What to render.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// Dataset root to write.
    pub out: PathBuf,
    /// Number of annotated frames (ids 0, 5, 10, ...).
    pub frames: usize,
    /// Number of pedestrians.
    pub people: usize,
    pub seed: u64,
    /// Size of the written images; intrinsics are scaled to it.
    pub size: ImageSize,
    /// Cameras to render, 0-based (C1 is 0). Calibrations and annotation
    /// entries are written for all seven; views not rendered get no boxes.
    pub cameras: Vec<usize>,
    /// Error of the written calibrations (images are always rendered with
    /// the exact cameras, which go to `calibrations_exact/`).
    pub calib_error: CalibrationError,
    /// Seed of the calibration error's random axes and directions.
    pub calib_seed: u64,
    /// Also write `detections/C1.txt …`: the simulated detector's boxes
    /// (MOTChallenge format; [`crate::detector`]).
    /// With it, `detections_full_body/C1.txt …` too: the same detector
    /// boxing each whole person ([`crate::detector::BoxExtent`]).
    pub detections: bool,
    /// How the people are drawn. [`SynthConfig::new`] draws mannequins, so
    /// that a configuration built in code fetches nothing unless it asks;
    /// `mvassoc synth` and `mvassoc demo` draw MakeHuman's people unless told
    /// `--bodies mannequin`.
    pub bodies: Bodies,
    /// The model cache the human assets come from (`None`: the default, see `mvassoc_fetch::models_dir`).
    pub models: Option<PathBuf>,
}

/// How the people are drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Bodies {
    /// Box-and-sphere mannequins (analytic, no download).
    #[default]
    Mannequin,
    /// MakeHuman bodies, rigged, walking and dressed (the assets are fetched by package name once).
    Human,
}

/// The folders of the simulated detections, one per [`crate::detector::BoxExtent`]:
/// `(folder, extent)`. Each holds `C1.txt …` and `sources/C1.txt …`
/// ([`mvassoc_datasets::SIMULATED_SOURCES_DIR`]).
pub const DETECTION_DIRS: [(&str, crate::detector::BoxExtent); 2] =
    [("detections", crate::detector::BoxExtent::Visible), ("detections_full_body", crate::detector::BoxExtent::FullBody)];

impl SynthConfig {
    /// The defaults: 25 people, seed 0, 1920x1080, all seven cameras.
    pub fn new(out: impl Into<PathBuf>, frames: usize) -> Self {
        Self {
            out: out.into(),
            frames,
            people: 25,
            seed: 0,
            size: NATIVE_SIZE,
            cameras: (0..NUM_CAMERAS).collect(),
            calib_error: CalibrationError::EXACT,
            calib_seed: 0,
            detections: false,
            bodies: Bodies::Mannequin,
            models: None,
        }
    }

    /// Checks the configuration; errors are one line.
    pub fn validate(&self) -> Result<(), SynthError> {
        if self.frames == 0 {
            return Err(SynthError::Config("--frames must be at least 1".into()));
        }
        if self.frames > 100_000 {
            return Err(SynthError::Config(format!("--frames {} is more than 100000", self.frames)));
        }
        if self.people > 500 {
            return Err(SynthError::Config(format!("--people {} is more than 500 (the grid holds fewer walkers)", self.people)));
        }
        if self.cameras.is_empty() {
            return Err(SynthError::Config("--cameras names no camera".into()));
        }
        if let Some(c) = self.cameras.iter().find(|&&c| c >= NUM_CAMERAS) {
            return Err(SynthError::Config(format!("camera {} does not exist (WILDTRACK has cameras 1..7)", c + 1)));
        }
        if self.size.width < 16 || self.size.height < 16 || self.size.width > 7680 || self.size.height > 4320 {
            return Err(SynthError::Config(format!("--size {} is outside 16x16..7680x4320", self.size)));
        }
        Ok(())
    }

    /// The cameras at the configured size, all seven.
    pub fn cameras_at_size(&self) -> Vec<Camera> {
        wildtrack_cameras().into_iter().map(|c| if self.size == NATIVE_SIZE { c } else { c.scaled_to(self.size) }).collect()
    }

    /// The scene these settings describe (the same for the same settings).
    /// With human bodies, their assets are read (and fetched when absent):
    /// an error is one line.
    pub fn scene(&self) -> Result<Scene, SynthError> {
        match self.bodies {
            Bodies::Mannequin => Ok(build_scene(&wildtrack_cameras(), self.people, self.frames, self.seed)),
            Bodies::Human => build_human_scene(&wildtrack_cameras(), self.people, self.frames, self.seed, self.models.as_deref()).map_err(SynthError::Config),
        }
    }
}

/// Errors of the renderer; one line each.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("{0}")]
    Config(String),
    #[error(transparent)]
    Io(#[from] mvassoc_datasets::DatasetError),
    #[error("{}: cannot encode image: {message}", path.display())]
    Encode { path: PathBuf, message: String },
}

/// The frame id of annotated frame `k` (0, 5, 10, ...).
pub fn frame_id(k: usize) -> u32 {
    k as u32 * FRAME_ID_STEP
}

/// One rendered frame: the views asked for, and the annotations of all seven.
pub struct FrameRender {
    pub frame_id: u32,
    /// `(camera index, render)` for each rendered camera.
    pub views: Vec<(usize, ViewRender)>,
    pub persons: Vec<Person>,
    /// Per person, per camera: the fraction of the body's pixels that are
    /// visible (occluders and the image border considered), where it has a box.
    pub visible_fractions: Vec<[Option<f64>; NUM_CAMERAS]>,
}

/// The annotation box of an actor in a camera, before visibility: the
/// projected body's horizontal extent, mirrored about the projected foot
/// point (so its bottom-centre is the foot, as the geometric method and
/// WILDTRACK's cylinder boxes assume), from the head top down to the foot.
/// `None` when part of the body is behind the camera or the box misses the image.
pub fn body_box(actor: &Actor, cam: &Camera) -> Option<PixelBox> {
    if let Some(m) = &actor.mesh {
        return mesh_box(m, cam);
    }
    let foot = actor.foot();
    if cam.depth(&foot) < 10.0 {
        return None;
    }
    let f = cam.project(&foot)?;
    let mut half: f64 = 0.0;
    let mut ymin = f.y;
    for p in actor.outline_points() {
        if cam.depth(&p) < 10.0 {
            return None;
        }
        let q = cam.project(&p)?;
        half = half.max((q.x - f.x).abs());
        ymin = ymin.min(q.y);
    }
    let b = PixelBox { xmin: f.x - half, ymin, xmax: f.x + half, ymax: f.y };
    let (w, h) = (cam.size.width as f64, cam.size.height as f64);
    let hits = b.xmax >= 0.0 && b.ymax >= 0.0 && b.xmin <= w - 1.0 && b.ymin <= h - 1.0;
    hits.then_some(b)
}

/// The annotation box of a mesh person: the projection of the whole body's
/// extremes (every drawn vertex, visible or not). `None` when part of the
/// body is behind the camera or the box misses the image.
pub fn mesh_box(m: &crate::raster::MeshActor, cam: &Camera) -> Option<PixelBox> {
    let mut b = PixelBox { xmin: f64::MAX, ymin: f64::MAX, xmax: f64::MIN, ymax: f64::MIN };
    for p in m.drawn_vertices() {
        let p = WorldPoint::from(*p);
        if cam.depth(&p) < 10.0 {
            return None;
        }
        let q = cam.project(&p)?;
        b = PixelBox { xmin: b.xmin.min(q.x), ymin: b.ymin.min(q.y), xmax: b.xmax.max(q.x), ymax: b.ymax.max(q.y) };
    }
    let (w, h) = (cam.size.width as f64, cam.size.height as f64);
    let hits = b.xmax >= 0.0 && b.ymax >= 0.0 && b.xmin <= w - 1.0 && b.ymin <= h - 1.0;
    hits.then_some(b)
}

fn in_image_fraction(b: &PixelBox, cam: &Camera) -> f64 {
    let (w, h) = (cam.size.width as f64, cam.size.height as f64);
    let iw = (b.xmax.min(w) - b.xmin.max(0.0)).max(0.0);
    let ih = (b.ymax.min(h) - b.ymin.max(0.0)).max(0.0);
    let a = b.area();
    if a > 0.0 {
        (iw * ih / a).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// Renders annotated frame `k` of a scene in memory.
pub fn render_frame(cfg: &SynthConfig, scene: &Scene, cameras: &[Camera], k: usize, buffers: bool) -> FrameRender {
    let fid = frame_id(k);
    let actors = actors_at(scene, k);
    let views: Vec<(usize, ViewRender)> = cfg
        .cameras
        .par_iter()
        .map(|&c| (c, render_view(&scene.set, &actors, &cameras[c], &Photometry::for_camera(cfg.seed, c), fid, buffers)))
        .collect();
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let (persons, visible_fractions) = actors
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let seen: Vec<Option<(PixelBox, f64)>> = (0..NUM_CAMERAS)
                .map(|c| {
                    let v = &views.iter().find(|(vc, _)| *vc == c)?.1;
                    let b = body_box(a, &cameras[c])?;
                    let unocc = v.unoccluded_pixels[i] as f64;
                    if unocc <= 0.0 {
                        return None;
                    }
                    // The body's whole projected area, estimated from the part inside the image.
                    let whole = unocc / in_image_fraction(&b, &cameras[c]).max(1e-6);
                    let frac = (v.visible_pixels[i] as f64 / whole).min(1.0);
                    (frac >= MIN_VISIBLE_FRACTION).then_some((b, frac))
                })
                .collect();
            let foot = a.foot();
            let position_id = desc.world_to_position(foot.x, foot.y).expect("walkers stay on the grid");
            let boxes = seen.iter().map(|s| s.map(|s| s.0)).collect();
            let fractions = std::array::from_fn(|c| seen[c].map(|s| s.1));
            (Person { person_id: i as i64, position_id, boxes }, fractions)
        })
        .unzip();
    FrameRender { frame_id: fid, views, persons, visible_fractions }
}

/// PNG bytes of an image (fast deflate, fixed filter: deterministic).
pub fn encode_png(img: &image::RgbImage, path: &Path) -> Result<Vec<u8>, SynthError> {
    use image::ImageEncoder;
    let mut buf = Vec::with_capacity(img.len() / 2);
    image::codecs::png::PngEncoder::new_with_quality(
        &mut buf,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    )
    .write_image(img.as_raw(), img.width(), img.height(), image::ExtendedColorType::Rgb8)
    .map_err(|e| SynthError::Encode { path: path.to_path_buf(), message: e.to_string() })?;
    Ok(buf)
}

/// Checks that the output folder can be created and written, before any work.
fn check_writable(out: &Path) -> Result<(), SynthError> {
    if out.exists() && !out.is_dir() {
        return Err(SynthError::Config(format!("{}: --out exists and is not a folder", out.display())));
    }
    create_dir_all(out)?;
    let probe = out.join(".mvassoc-synth-probe");
    std::fs::write(&probe, b"")
        .map_err(|e| SynthError::Config(format!("{}: output folder is not writable: {e}", out.display())))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Makes `out` ready: an empty or new folder is used as it is; a folder
/// written by an earlier `mvassoc synth` run (it has [`METADATA_FILE`]) loses
/// that run's frames first (annotations before images), so no frame of the
/// old run can mix with the new one; any other non-empty folder is refused,
/// so a real dataset is never overwritten.
fn prepare_out(out: &Path) -> Result<(), SynthError> {
    let read = |d: &Path| -> Result<Vec<PathBuf>, SynthError> {
        Ok(std::fs::read_dir(d)
            .map_err(|e| SynthError::Config(format!("{}: cannot list the output folder: {e}", d.display())))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect())
    };
    let entries = read(out)?;
    if entries.is_empty() {
        return Ok(());
    }
    if !out.join(METADATA_FILE).is_file() {
        return Err(SynthError::Config(format!(
            "{}: folder is not empty and was not written by mvassoc synth (no {METADATA_FILE}); choose a new or empty folder",
            out.display()
        )));
    }
    let frame_file = |p: &Path, ext: &str| {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        name.starts_with(".tmp-")
            || (p.extension().is_some_and(|e| e == ext) && p.file_stem().and_then(|s| s.to_str()).is_some_and(|s| s.parse::<u32>().is_ok()))
    };
    // An earlier run's detections must not survive into this one.
    for (dir, _) in DETECTION_DIRS {
        let _ = std::fs::remove_dir_all(out.join(dir));
    }
    let _ = std::fs::remove_file(out.join(VISIBILITY_FILE));
    let mut dirs = vec![(out.join("annotations_positions"), "json")];
    dirs.extend((1..=NUM_CAMERAS).map(|c| (out.join(format!("Image_subsets/C{c}")), "png")));
    for (dir, ext) in dirs {
        if !dir.is_dir() {
            continue;
        }
        for p in read(&dir)? {
            if p.is_file() && frame_file(&p, ext) {
                std::fs::remove_file(&p)
                    .map_err(|e| SynthError::Config(format!("{}: cannot remove the earlier run's file: {e}", p.display())))?;
            }
        }
    }
    Ok(())
}

/// Writes the calibrations (all seven cameras, at the configured size):
/// `calibrations/` as the dataset's users get them (off by `calib_error`),
/// `calibrations_exact/` the cameras the images were rendered with.
fn write_calibrations(cfg: &SynthConfig, cameras: &[Camera]) -> Result<(), SynthError> {
    let desc = DatasetDescription::of(DatasetKind::Wildtrack);
    let exact: Vec<(Vector3<f64>, Vector3<f64>)> = (0..cameras.len())
        .map(|c| {
            // The published rvec itself (not a round trip through R), so the
            // exact extrinsics are byte for byte WILDTRACK's.
            let (_, rvec, tvec) = wildtrack_calibration(c);
            debug_assert!((rotation_to_rvec(&cameras[c].r) - rvec).norm() < 1e-9);
            (rvec, tvec)
        })
        .collect();
    let written: Vec<(Vector3<f64>, Vector3<f64>)> = if cfg.calib_error.is_exact() {
        exact.clone()
    } else {
        perturb_rig(cameras, cfg.calib_error, desc.units_per_cm, cfg.calib_seed)
            .iter()
            .map(|cam| (rotation_to_rvec(&cam.r), cam.t))
            .collect()
    };
    for (folder, poses) in [("calibrations", &written), ("calibrations_exact", &exact)] {
        let intr = cfg.out.join(folder).join("intrinsic_zero");
        let extr = cfg.out.join(folder).join("extrinsic");
        create_dir_all(&intr)?;
        create_dir_all(&extr)?;
        for ((name, cam), (rvec, tvec)) in desc.camera_names.iter().zip(cameras).zip(poses.iter()) {
            write_intrinsics(&intr.join(format!("intr_{name}.xml")), &cam.k)?;
            write_extrinsics(&extr.join(format!("extr_{name}.xml")), rvec, tvec)?;
        }
    }
    Ok(())
}

fn write_metadata(cfg: &SynthConfig) -> Result<(), SynthError> {
    let meta = serde_json::json!({
        "generator": "mvassoc synth",
        "image_size": cfg.size.to_string(),
        "cameras": cfg.cameras.iter().map(|c| c + 1).collect::<Vec<_>>(),
        "frames": cfg.frames,
        "people": cfg.people,
        "seed": cfg.seed,
        "calib_error": { "rotation_deg": cfg.calib_error.rotation_deg, "centre_cm": cfg.calib_error.centre_cm },
        "calib_seed": cfg.calib_seed,
        "detections": cfg.detections,
        "bodies": match cfg.bodies { Bodies::Mannequin => "mannequin", Bodies::Human => "human" },
    });
    let text = serde_json::to_string_pretty(&meta).expect("metadata serialises") + "\n";
    write_atomic(&cfg.out.join(METADATA_FILE), text.as_bytes())?;
    Ok(())
}

/// Renders and writes the whole dataset. `progress(done, total)` is called
/// after each frame. Every file is written atomically (temporary file and
/// rename), a frame's annotations after its images, so an interrupted run
/// leaves only whole files and every annotated frame has all its images.
/// `out` must be new, empty, or an earlier output of this function.
pub fn render_dataset(cfg: &SynthConfig, mut progress: impl FnMut(usize, usize)) -> Result<(), SynthError> {
    cfg.validate()?;
    // The scene first: bodies whose assets cannot be read leave the folder untouched.
    let scene = cfg.scene()?;
    check_writable(&cfg.out)?;
    prepare_out(&cfg.out)?;
    let cameras = cfg.cameras_at_size();
    write_calibrations(cfg, &cameras)?;
    write_metadata(cfg)?;
    let ann_dir = cfg.out.join("annotations_positions");
    create_dir_all(&ann_dir)?;
    for &c in &cfg.cameras {
        create_dir_all(&cfg.out.join(format!("Image_subsets/C{}", c + 1)))?;
    }
    let models = DETECTION_DIRS.map(|(_, extent)| crate::detector::DetectorModel { extent, ..Default::default() });
    // Per detection folder and camera: the MOTChallenge lines, and the same
    // lines with the simulated person's id (`sources/`).
    let mut mot: [Vec<[String; 2]>; 2] = [vec![Default::default(); NUM_CAMERAS], vec![Default::default(); NUM_CAMERAS]];
    let mut visibility = String::from("frame,camera,personID,visible_fraction\n");
    progress(0, cfg.frames);
    for k in 0..cfg.frames {
        let fr = render_frame(cfg, &scene, &cameras, k, cfg.detections);
        if cfg.detections {
            let people = scene.looks.len();
            let found: Vec<(usize, [[String; 2]; 2])> = fr
                .views
                .par_iter()
                .map(|(c, v)| {
                    let cam = &cameras[*c];
                    let heights = |x: f64, y: f64| -> Option<f64> {
                        let g = cam.back_project_to_plane(&mvassoc_geometry::Pixel::new(x, y), 0.0)?;
                        let head = cam.project(&mvassoc_geometry::WorldPoint::new(g.x, g.y, 170.0))?;
                        (y - head.y > 0.0).then_some(y - head.y)
                    };
                    let seed = cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ ((*c as u64) << 32) ^ fr.frame_id as u64;
                    let bodies: Vec<Option<PixelBox>> = fr.persons.iter().map(|p| p.boxes[*c]).collect();
                    let lines = models.map(|model| {
                        let dets = crate::detector::detect(v, &bodies, cfg.size.width, cfg.size.height, people, &heights, &model, seed);
                        [crate::detector::mot_lines(fr.frame_id, &dets), crate::detector::source_lines(fr.frame_id, &dets)]
                    });
                    (*c, lines)
                })
                .collect();
            for (c, lines) in found {
                for (files, [boxes, sources]) in mot.iter_mut().zip(lines) {
                    files[c][0].push_str(&boxes);
                    files[c][1].push_str(&sources);
                }
            }
        }
        fr.views.par_iter().try_for_each(|(c, v)| -> Result<(), SynthError> {
            let path = cfg.out.join(format!("Image_subsets/C{}/{:08}.png", c + 1, fr.frame_id));
            let bytes = encode_png(&v.rgb, &path)?;
            write_atomic(&path, &bytes)?;
            Ok(())
        })?;
        write_annotations(&ann_dir.join(format!("{:08}.json", fr.frame_id)), &fr.persons)?;
        for (i, fractions) in fr.visible_fractions.iter().enumerate() {
            for (c, f) in fractions.iter().enumerate() {
                if let Some(f) = f {
                    visibility.push_str(&format!("{},{},{i},{f:.4}\n", fr.frame_id, c + 1));
                }
            }
        }
        progress(k + 1, cfg.frames);
    }
    // Written at the end, whole: how much of each boxed person shows.
    write_atomic(&cfg.out.join(VISIBILITY_FILE), visibility.as_bytes())?;
    if cfg.detections {
        // Written at the end, each file whole: an interrupted run leaves none.
        for ((dir, _), files) in DETECTION_DIRS.iter().zip(&mot) {
            let dir = cfg.out.join(dir);
            create_dir_all(&dir.join(SOURCES_DIR))?;
            for (c, [boxes, sources]) in files.iter().enumerate() {
                write_atomic(&dir.join(format!("C{}.txt", c + 1)), boxes.as_bytes())?;
                write_atomic(&dir.join(SOURCES_DIR).join(format!("C{}.txt", c + 1)), sources.as_bytes())?;
            }
        }
    }
    Ok(())
}
