use crate::annotations::{parse_annotations, FrameAnnotations};
use crate::calibration::{parse_extrinsics, read_intrinsics};
use crate::cameras_json::read_cameras_json;
use crate::description::{DatasetDescription, DatasetKind};
use crate::DatasetError;
use crate::ids::{CameraIndex, FrameId};
use mvassoc_geometry::{Camera, ImageSize};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// A dataset on disk in the WILDTRACK layout.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The dataset folder (holding `calibrations/`, `annotations_positions/`, ...).
    pub root: PathBuf,
    /// Camera names, native size, ground grid and unit of the dataset's kind.
    pub description: DatasetDescription,
    /// Cameras at native resolution, in camera order.
    pub cameras: Vec<Camera>,
    /// Frames that have annotations (and images in every view, when the
    /// dataset has `Image_subsets`), sorted.
    pub frames: Vec<FrameId>,
    /// Whether `Image_subsets` exists.
    pub has_images: bool,
    /// Whether `annotations_positions` exists. A rig's own recordings
    /// (`mvassoc ingest`) have images and no annotations: their frames are
    /// those with an image in every view, each with no annotated person.
    pub has_annotations: bool,
}

impl Dataset {
    /// Opens a dataset: reads every calibration and lists the frames. The
    /// kind is detected from the calibration file names unless given.
    ///
    /// The bundled fixture (WILDTRACK's real calibrations, 40 annotated frames,
    /// no images):
    ///
    /// ```
    /// use mvassoc_datasets::{CameraIndex, Dataset, DatasetKind};
    /// use std::path::Path;
    ///
    /// let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-mini");
    /// let ds = Dataset::open(&root, None)?;
    /// assert_eq!(ds.description.kind, DatasetKind::Wildtrack);
    /// assert_eq!(ds.num_cameras(), 7);
    /// assert!(!ds.has_images);
    ///
    /// // Boxes of the first frame seen by C1 (native 1920x1080 pixels).
    /// let first = ds.annotations(ds.frames[0])?;
    /// let boxes = first.boxes_in(CameraIndex::from_one_based(1).unwrap());
    /// assert!(boxes.iter().all(|(_, b)| b.xmin <= b.xmax && b.ymin <= b.ymax));
    /// # Ok::<(), mvassoc_datasets::DatasetError>(())
    /// ```
    pub fn open(root: &Path, kind: Option<DatasetKind>) -> Result<Self, DatasetError> {
        Self::open_with(root, kind, None)
    }

    /// The calibration of a dataset folder (or of `calibration` given for it)
    /// without its frames: what a live rig needs (`mvassoc serve`). The
    /// folder needs no annotations.
    pub fn open_calibration(root: &Path, kind: Option<DatasetKind>, calibration: Option<&Path>) -> Result<(DatasetDescription, Vec<Camera>), DatasetError> {
        let (description, cameras, _) = Self::calibration(root, kind, calibration)?;
        Ok((description, cameras))
    }

    /// The description, cameras and rendered-camera list of [`Self::open_with`].
    #[allow(clippy::type_complexity)]
    fn calibration(root: &Path, kind: Option<DatasetKind>, calibration: Option<&Path>) -> Result<(DatasetDescription, Vec<Camera>, Option<Vec<usize>>), DatasetError> {
        if !root.is_dir() {
            return Err(DatasetError::new(root, "dataset folder not found"));
        }
        let calib_dir = root.join("calibrations");
        let own_intr = intrinsic_dir(&calib_dir);
        let detect = |dir: &Path, kind: Option<DatasetKind>| -> Result<DatasetKind, DatasetError> {
            match kind {
                Some(k) => Ok(k),
                None => DatasetDescription::detect(dir).ok_or_else(|| {
                    DatasetError::new(
                        dir,
                        "cannot tell the dataset kind (no intr_CVLab1.xml or intr_Camera1.xml); pass --dataset-kind",
                    )
                }),
            }
        };
        // A rig described by one cameras.json at the root (`mvassoc ingest --calibration FILE`).
        let own_json = root.join(CAMERAS_JSON_FILE);
        if calibration.is_none() && own_intr.is_none() && own_json.is_file() {
            return Self::calibration(root, kind, Some(&own_json));
        }
        Ok(match calibration {
            None => {
                let intr_dir = own_intr.ok_or_else(|| {
                    DatasetError::new(calib_dir.join("intrinsic_zero"), "calibration folder not found (nor intrinsic_original)")
                })?;
                let mut description = DatasetDescription::of(detect(&intr_dir, kind)?);
                let rendered = read_synth_metadata(root, &mut description)?;
                let cameras = load_cameras_from(&intr_dir, &calib_dir.join("extrinsic"), &description)?;
                (description, cameras, rendered)
            }
            Some(dir) if dir.is_dir() => {
                let kind = match (kind, &own_intr) {
                    (Some(k), _) => k,
                    (None, Some(own)) if DatasetDescription::detect(dir).is_none() => detect(own, None)?,
                    _ => detect(dir, None)?,
                };
                let mut description = DatasetDescription::of(kind);
                let rendered = read_synth_metadata(root, &mut description)?;
                let cameras = load_cameras_from(dir, &calib_dir.join("extrinsic"), &description)?;
                (description, cameras, rendered)
            }
            Some(file) => {
                let rig = read_cameras_json(file)?;
                let kind = match (kind, &own_intr) {
                    (Some(k), _) => k,
                    (None, Some(own)) => detect(own, None)?,
                    (None, None) => DatasetKind::Wildtrack,
                };
                let mut description = DatasetDescription::of(kind);
                let rendered = read_synth_metadata(root, &mut description)?;
                if own_intr.is_some() && rig.cameras.len() != description.num_cameras() {
                    return Err(DatasetError::new(
                        file,
                        format!(
                            "has {} cameras, but the dataset {} has {} ({kind})",
                            rig.cameras.len(),
                            root.display(),
                            description.num_cameras()
                        ),
                    ));
                }
                description.camera_names = rig.names.clone();
                let size = rig.cameras[0].size;
                if let Some(i) = rig.cameras.iter().position(|c| c.size != size) {
                    return Err(DatasetError::new(
                        file,
                        format!("cameras[{i}].image_size: {} differs from cameras[0]'s {size} (one image size per rig)", rig.cameras[i].size),
                    ));
                }
                description.native_size = size;
                // The kind's grid is a place on the ground: carried into the file's unit.
                let f = rig.units_per_cm / description.units_per_cm;
                description.origin = (description.origin.0 * f, description.origin.1 * f);
                description.cell *= f;
                description.units_per_cm = rig.units_per_cm;
                if let Some(g) = rig.grid {
                    description.origin = g.origin;
                    description.cell = g.cell;
                    description.grid_cols = g.cols;
                    description.grid_rows = g.rows;
                }
                if let Some(c) = rendered.as_ref().and_then(|r| r.iter().find(|&&c| c >= rig.cameras.len())) {
                    return Err(DatasetError::new(root.join(SYNTH_METADATA_FILE), format!("cameras: {} is not a camera of {}", c + 1, file.display())));
                }
                (description, rig.cameras, rendered)
            }
        })
    }

    /// [`Self::open`] with the calibration taken from elsewhere
    /// (`--calibration`, docs/METHOD.md §7.2): a `cameras.json` file (the
    /// whole rig: cameras, image size, unit, optionally the ground grid), or a
    /// folder of intrinsic files in WILDTRACK's layout (`intr_NAME.xml|yml`,
    /// e.g. `calibrations/intrinsic_original`; the extrinsics stay the
    /// dataset's). Without it the dataset's `calibrations/intrinsic_zero` is
    /// read, or `calibrations/intrinsic_original` when that is the only one.
    ///
    /// A dataset with a `cameras.json` needs no `calibrations/` folder; when it
    /// has one, the file must have as many cameras as the dataset.
    pub fn open_with(root: &Path, kind: Option<DatasetKind>, calibration: Option<&Path>) -> Result<Self, DatasetError> {
        let (description, cameras, rendered) = Self::calibration(root, kind, calibration)?;
        let ann_dir = root.join("annotations_positions");
        let img_dir = root.join("Image_subsets");
        let has_images = img_dir.is_dir();
        let has_annotations = ann_dir.is_dir() || !has_images;
        let annotated = if has_annotations { Some(list_frames(&ann_dir, &["json"])?) } else { None };
        let frames = if has_images {
            let mut common = annotated;
            for c in 0..cameras.len() {
                if rendered.as_ref().is_some_and(|r| !r.contains(&c)) {
                    continue;
                }
                let d = img_dir.join(format!("C{}", c + 1));
                let imgs = list_frames(&d, &["png", "jpg", "jpeg"])?;
                common = Some(match common {
                    Some(s) => s.intersection(&imgs).copied().collect(),
                    None => imgs,
                });
            }
            common.unwrap_or_default()
        } else {
            annotated.unwrap_or_default()
        };
        if frames.is_empty() {
            return Err(DatasetError::new(
                root,
                "no frame has annotations (and images in every camera); nothing to evaluate",
            ));
        }
        Ok(Self { root: root.to_path_buf(), description, cameras, frames: frames.into_iter().collect(), has_images, has_annotations })
    }

    /// Number of cameras (7 for WILDTRACK).
    pub fn num_cameras(&self) -> usize {
        self.cameras.len()
    }

    /// The camera with a given index, or an error naming the dataset.
    pub fn camera(&self, c: CameraIndex) -> Result<&Camera, DatasetError> {
        self.cameras.get(c.0).ok_or_else(|| {
            DatasetError::new(&self.root, format!("camera {c} does not exist (this dataset has C1..C{})", self.num_cameras()))
        })
    }

    /// The annotation file of a frame, `annotations_positions/%08d.json`.
    pub fn annotation_path(&self, f: FrameId) -> PathBuf {
        self.root.join("annotations_positions").join(format!("{f}.json"))
    }

    /// Reads and checks the annotations of a frame (boxes at native resolution).
    pub fn annotations(&self, f: FrameId) -> Result<FrameAnnotations, DatasetError> {
        if !self.has_annotations {
            return Ok(FrameAnnotations { frame: f, persons: Vec::new() });
        }
        parse_annotations(&self.annotation_path(f), f, self.num_cameras())
    }

    /// The image file of a camera and frame (PNG, or JPEG when that exists).
    pub fn image_path(&self, c: CameraIndex, f: FrameId) -> PathBuf {
        let dir = self.root.join("Image_subsets").join(format!("C{}", c.one_based()));
        for ext in ["png", "jpg", "jpeg"] {
            let p = dir.join(format!("{f}.{ext}"));
            if p.is_file() {
                return p;
            }
        }
        dir.join(format!("{f}.png"))
    }

    /// Loads an image in colour, checking it has the calibration's size.
    pub fn load_image(&self, c: CameraIndex, f: FrameId) -> Result<image::RgbImage, DatasetError> {
        let p = self.image_path(c, f);
        let img = load_rgb(&p)?;
        let want = self.description.native_size;
        if ImageSize::new(img.width(), img.height()) != want {
            return Err(DatasetError::new(
                &p,
                format!("image is {}x{}, but the calibration is for {want}", img.width(), img.height()),
            ));
        }
        Ok(img)
    }

    /// Selects frames by a user range: `A-B` (ids from A to B inclusive),
    /// `A,B,C` (ids), or `first:N` (the first N frames). Errors when nothing
    /// matches.
    pub fn select_frames(&self, spec: &str) -> Result<Vec<FrameId>, String> {
        let spec = spec.trim();
        let chosen: Vec<FrameId> = if let Some(n) = spec.strip_prefix("first:") {
            let n: usize = n.parse().map_err(|_| format!("--frames '{spec}': '{n}' is not a count"))?;
            self.frames.iter().take(n).copied().collect()
        } else if let Some((a, b)) = spec.split_once('-') {
            let p = |s: &str| s.trim().parse::<u32>().map_err(|_| format!("--frames '{spec}': '{s}' is not a frame id"));
            let (a, b) = (p(a)?, p(b)?);
            self.frames.iter().filter(|f| f.0 >= a && f.0 <= b).copied().collect()
        } else {
            let ids: Result<Vec<u32>, String> = spec
                .split(',')
                .map(|s| s.trim().parse::<u32>().map_err(|_| format!("--frames '{spec}': '{s}' is not a frame id")))
                .collect();
            let ids = ids?;
            for id in &ids {
                if !self.frames.contains(&FrameId(*id)) {
                    return Err(format!("--frames: frame {id} is not in the dataset"));
                }
            }
            ids.into_iter().map(FrameId).collect()
        };
        if chosen.is_empty() {
            let (lo, hi) = (self.frames[0], self.frames[self.frames.len() - 1]);
            return Err(format!(
                "--frames '{spec}' names no frame of the dataset (it has {} frames, ids {} to {})",
                self.frames.len(),
                lo.0,
                hi.0
            ));
        }
        Ok(chosen)
    }
}

/// The rig file a dataset may hold at its root instead of `calibrations/`.
pub const CAMERAS_JSON_FILE: &str = "cameras.json";

/// Name of the metadata file `mvassoc synth` writes at a dataset's root.
pub const SYNTH_METADATA_FILE: &str = "mvassoc-synth.json";

/// Reads `mvassoc-synth.json` when the dataset has one (a dataset rendered by
/// `mvassoc synth`): its `"image_size"` ("WxH") replaces the description's
/// native size (the calibrations were written for it), and its `"cameras"`
/// (1-based) are the only ones with images; returned 0-based. Real datasets
/// have no such file and are read exactly as before.
fn read_synth_metadata(root: &Path, description: &mut DatasetDescription) -> Result<Option<Vec<usize>>, DatasetError> {
    let path = root.join(SYNTH_METADATA_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    let text = crate::io::read_text(&path)?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| DatasetError::new(&path, format!("malformed JSON: {e}")))?;
    if let Some(size) = v.get("image_size") {
        let s = size.as_str().ok_or_else(|| DatasetError::new(&path, "image_size is not a \"WxH\" string"))?;
        // The value is shown escaped ({s:?}): a "\n" in the JSON string must not
        // break the error's one line.
        description.native_size = s.parse::<ImageSize>().map_err(|_| {
            DatasetError::new(&path, format!("image_size {s:?} is not \"WxH\" with positive integers (e.g. \"1280x720\")"))
        })?;
    }
    let Some(cams) = v.get("cameras") else { return Ok(None) };
    let list = cams.as_array().ok_or_else(|| DatasetError::new(&path, "cameras is not a list"))?;
    let mut out = Vec::new();
    for c in list {
        match c.as_u64() {
            Some(n) if n >= 1 && (n as usize) <= description.num_cameras() => out.push(n as usize - 1),
            _ => return Err(DatasetError::new(&path, format!("cameras: {c} is not a camera of this dataset"))),
        }
    }
    Ok(Some(out))
}

/// The intrinsic folder of a `calibrations` folder: `intrinsic_zero` (for the
/// undistorted images WILDTRACK's `Image_subsets` hold) when it exists, else
/// `intrinsic_original` (with distortion: the images are then the original,
/// distorted ones).
pub fn intrinsic_dir(calib_dir: &Path) -> Option<PathBuf> {
    ["intrinsic_zero", "intrinsic_original"].into_iter().map(|d| calib_dir.join(d)).find(|d| d.is_dir())
}

/// A calibration file `PREFIX_NAME.xml` (or `.yml`, `.yaml`) in `dir`.
fn calibration_file(dir: &Path, prefix: &str, name: &str) -> Option<PathBuf> {
    ["xml", "yml", "yaml"].into_iter().map(|e| dir.join(format!("{prefix}_{name}.{e}"))).find(|p| p.is_file())
}

/// Reads the cameras of a dataset from its `calibrations` folder
/// (`intrinsic_zero/intr_NAME.xml`, or `intrinsic_original/` when there is no
/// `intrinsic_zero`, and `extrinsic/extr_NAME.xml` for every camera of the
/// description), at the description's native size.
pub fn load_cameras(calib_dir: &Path, description: &DatasetDescription) -> Result<Vec<Camera>, DatasetError> {
    let intr = intrinsic_dir(calib_dir).unwrap_or_else(|| calib_dir.join("intrinsic_zero"));
    load_cameras_from(&intr, &calib_dir.join("extrinsic"), description)
}

/// Reads the cameras from an intrinsic and an extrinsic folder
/// (`intr_NAME` and `extr_NAME`, FileStorage `.xml`, `.yml` or `.yaml`), with
/// the distortion the intrinsic files give, at the description's native size.
pub fn load_cameras_from(intr_dir: &Path, extr_dir: &Path, description: &DatasetDescription) -> Result<Vec<Camera>, DatasetError> {
    let mut cameras = Vec::new();
    for name in &description.camera_names {
        let n = cameras.len() + 1;
        let find = |dir: &Path, prefix: &str| {
            calibration_file(dir, prefix, name).ok_or_else(|| {
                DatasetError::new(dir.join(format!("{prefix}_{name}.xml")), format!("calibration of camera {name} (C{n}) is missing"))
            })
        };
        let ip = find(intr_dir, "intr")?;
        let ep = find(extr_dir, "extr")?;
        let intr = read_intrinsics(&ip)?;
        let (r, t) = parse_extrinsics(&ep)?;
        let cam = Camera::from_rvec(intr.k, r, t, description.native_size).map_err(|e| DatasetError::new(&ep, e.to_string()))?;
        let cam = cam.with_distortion(intr.distortion).map_err(|e| DatasetError::new(&ip, e.to_string()))?;
        cameras.push(cam);
    }
    Ok(cameras)
}

/// Loads an image file as RGB, with one-line errors naming the file.
pub fn load_rgb(p: &Path) -> Result<image::RgbImage, DatasetError> {
    let meta = std::fs::metadata(p).map_err(|_| DatasetError::new(p, "image file not found"))?;
    if meta.len() == 0 {
        return Err(DatasetError::new(p, "image file is empty"));
    }
    let img = image::open(p).map_err(|e| DatasetError::new(p, format!("cannot decode image: {e}")))?;
    Ok(img.to_rgb8())
}

fn list_frames(dir: &Path, exts: &[&str]) -> Result<BTreeSet<FrameId>, DatasetError> {
    let rd = std::fs::read_dir(dir).map_err(|_| DatasetError::new(dir, "folder not found"))?;
    let mut out = BTreeSet::new();
    for entry in rd.flatten() {
        let p = entry.path();
        let ok_ext = p.extension().and_then(|e| e.to_str()).is_some_and(|e| exts.contains(&e.to_ascii_lowercase().as_str()));
        if !ok_ext {
            continue;
        }
        if let Some(id) = p.file_stem().and_then(|s| s.to_str()).and_then(|s| s.parse::<u32>().ok()) {
            out.insert(FrameId(id));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod synth_metadata_tests {
    use super::*;

    fn write_dataset(dir: &Path, meta: Option<&str>, image_cams: &[usize]) {
        let d = DatasetDescription::of(DatasetKind::Wildtrack);
        let k = nalgebra::Matrix3::new(435.0, 0.0, 240.0, 0.0, 435.0, 135.0, 0.0, 0.0, 1.0);
        for name in &d.camera_names {
            std::fs::create_dir_all(dir.join("calibrations/intrinsic_zero")).unwrap();
            std::fs::create_dir_all(dir.join("calibrations/extrinsic")).unwrap();
            crate::write_intrinsics(&dir.join(format!("calibrations/intrinsic_zero/intr_{name}.xml")), &k).unwrap();
            crate::write_extrinsics(
                &dir.join(format!("calibrations/extrinsic/extr_{name}.xml")),
                &nalgebra::Vector3::new(1.7, 0.4, -0.3),
                &nalgebra::Vector3::new(0.0, 0.0, 1000.0),
            )
            .unwrap();
        }
        std::fs::create_dir_all(dir.join("annotations_positions")).unwrap();
        std::fs::write(dir.join("annotations_positions/00000000.json"), "[]").unwrap();
        for c in image_cams {
            let p = dir.join(format!("Image_subsets/C{}", c + 1));
            std::fs::create_dir_all(&p).unwrap();
            image::RgbImage::new(480, 270).save(p.join("00000000.png")).unwrap();
        }
        if let Some(m) = meta {
            std::fs::write(dir.join(SYNTH_METADATA_FILE), m).unwrap();
        }
    }

    #[test]
    fn synth_metadata_sets_the_image_size_and_the_rendered_cameras() {
        let t = tempfile::tempdir().unwrap();
        write_dataset(t.path(), Some(r#"{"image_size": "480x270", "cameras": [1, 4]}"#), &[0, 3]);
        let ds = Dataset::open(t.path(), None).unwrap();
        assert_eq!(ds.description.native_size, ImageSize::new(480, 270));
        assert!(ds.cameras.iter().all(|c| c.size == ImageSize::new(480, 270)));
        assert_eq!(ds.frames, vec![FrameId(0)]);
        assert_eq!(ds.load_image(CameraIndex(3), FrameId(0)).unwrap().width(), 480);
        assert!(ds.load_image(CameraIndex(1), FrameId(0)).is_err());
    }

    #[test]
    fn without_metadata_every_camera_needs_images_at_native_size() {
        let t = tempfile::tempdir().unwrap();
        write_dataset(t.path(), None, &[0, 3]);
        assert!(Dataset::open(t.path(), None).is_err(), "C2 has no images");
        let t = tempfile::tempdir().unwrap();
        write_dataset(t.path(), Some(r#"{"image_size": "480 by 270"}"#), &[0, 3]);
        let e = Dataset::open(t.path(), None).unwrap_err().to_string();
        assert!(e.contains(SYNTH_METADATA_FILE) && e.contains("\"480 by 270\""), "{e}");
    }

    #[test]
    fn a_bad_image_size_is_reported_on_one_line() {
        // Found by the fuzz suite (tests/fuzz.rs): the raw value, with the
        // newline its JSON escape decodes to, was copied into the message.
        let t = tempfile::tempdir().unwrap();
        write_dataset(t.path(), Some(r#"{"image_size": "\nNaNx720"}"#), &[]);
        let e = Dataset::open(t.path(), None).unwrap_err().to_string();
        assert!(e.contains(SYNTH_METADATA_FILE) && e.contains(r#""\nNaNx720""#), "{e}");
        assert!(!e.contains('\n'), "one line: {e}");
    }
}

#[cfg(test)]
mod calibration_choice_tests {
    use super::*;
    use crate::cameras_json::write_cameras_json;

    /// The mini fixture's calibrations and two annotated frames, without images.
    fn mini(dir: &Path) {
        let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/wildtrack-mini");
        for sub in ["calibrations/intrinsic_zero", "calibrations/extrinsic"] {
            std::fs::create_dir_all(dir.join(sub)).unwrap();
            for e in std::fs::read_dir(fixture.join(sub)).unwrap() {
                let e = e.unwrap();
                std::fs::copy(e.path(), dir.join(sub).join(e.file_name())).unwrap();
            }
        }
        std::fs::create_dir_all(dir.join("annotations_positions")).unwrap();
        std::fs::write(dir.join("annotations_positions/00000000.json"), "[]").unwrap();
    }

    const DIST: &str = "-0.26 0.08 0.0012 -0.0007 -0.01";

    /// Turns the intrinsic files of `from` into distorted ones in `to`.
    fn distorted_copy(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).unwrap();
        for e in std::fs::read_dir(from).unwrap() {
            let e = e.unwrap();
            let text = std::fs::read_to_string(e.path()).unwrap();
            let i = text.rfind("<data>").unwrap();
            let j = text.rfind("</data>").unwrap();
            let out = format!("{}<data>{DIST}{}", &text[..i], &text[j..]);
            std::fs::write(to.join(e.file_name()), out).unwrap();
        }
    }

    #[test]
    fn intrinsic_original_is_read_when_it_is_the_only_one_or_chosen() {
        let t = tempfile::tempdir().unwrap();
        mini(t.path());
        let zero = t.path().join("calibrations/intrinsic_zero");
        let original = t.path().join("calibrations/intrinsic_original");
        distorted_copy(&zero, &original);
        // Both present: intrinsic_zero (the undistorted Image_subsets) wins.
        let ds = Dataset::open(t.path(), None).unwrap();
        assert!(ds.cameras.iter().all(|c| !c.is_distorted()));
        // Chosen with --calibration DIR.
        let ds = Dataset::open_with(t.path(), None, Some(&original)).unwrap();
        assert!(ds.cameras.iter().all(|c| c.distortion.coefficients() == [-0.26, 0.08, 0.0012, -0.0007, -0.01]));
        // The only one.
        std::fs::remove_dir_all(&zero).unwrap();
        let ds = Dataset::open(t.path(), None).unwrap();
        assert_eq!(ds.description.kind, DatasetKind::Wildtrack);
        assert!(ds.cameras.iter().all(|c| c.is_distorted()));
        // Neither.
        std::fs::remove_dir_all(&original).unwrap();
        let e = Dataset::open(t.path(), None).unwrap_err().to_string();
        assert!(e.contains("intrinsic_zero: calibration folder not found"), "{e}");
    }

    #[test]
    fn cameras_json_replaces_the_calibration() {
        let t = tempfile::tempdir().unwrap();
        mini(t.path());
        let own = Dataset::open(t.path(), None).unwrap();
        let names: Vec<String> = (1..=7).map(|i| format!("cam{i}")).collect();
        let d = mvassoc_geometry::Distortion::new([-0.2, 0.05, 0.0, 0.0, 0.0]).unwrap();
        let cams: Vec<Camera> = own.cameras.iter().map(|c| c.clone().with_distortion(d).unwrap()).collect();
        let json = t.path().join("cameras.json");
        write_cameras_json(&json, "m", &names, &cams, None).unwrap();
        let ds = Dataset::open_with(t.path(), None, Some(&json)).unwrap();
        assert_eq!(ds.cameras.len(), 7);
        assert!(ds.cameras.iter().all(|c| c.distortion == d));
        // The unit is the file's; the WILDTRACK grid is carried into metres.
        assert_eq!(ds.description.units_per_cm, 0.01);
        assert!((ds.description.cell - 0.025).abs() < 1e-15 && (ds.description.origin.0 + 3.0).abs() < 1e-12);
        // Too few cameras for the dataset: one line naming the file.
        write_cameras_json(&json, "cm", &names[..6], &cams[..6], None).unwrap();
        let e = Dataset::open_with(t.path(), None, Some(&json)).unwrap_err().to_string();
        assert!(e.contains("cameras.json: has 6 cameras, but the dataset") && e.contains("has 7 (wildtrack)"), "{e}");
        // Without calibrations/ at all, the file alone defines the rig.
        std::fs::remove_dir_all(t.path().join("calibrations")).unwrap();
        let ds = Dataset::open_with(t.path(), None, Some(&json)).unwrap();
        assert_eq!((ds.cameras.len(), ds.description.camera_names[5].as_str()), (6, "cam6"));
        // A cameras.json at the root is the rig without --calibration (an ingested rig's).
        let ds = Dataset::open(t.path(), None).unwrap();
        assert_eq!(ds.cameras.len(), 6);
        std::fs::remove_file(&json).unwrap();
        assert!(Dataset::open(t.path(), None).is_err());
    }
}
