//! The messages of the live mode (docs/METHOD.md §10.2) and their validation. A
//! message that fails is dead-lettered with the one-line reason these
//! functions return; none of them panics on any input.

use crate::names::Rig;
use mvassoc_datasets::identities::GlobalPerson;
use mvassoc_geometry::{ImageSize, PixelBox};
use serde::{Deserialize, Serialize};

/// The frame message's schema tag.
pub const FRAME_SCHEMA: &str = "mvassoc.frame/1";
/// The identities message's schema tag.
pub const IDENTITIES_SCHEMA: &str = "mvassoc.identities/1";
/// The largest frame message, bytes (1 MiB).
pub const MAX_FRAME_BYTES: usize = 1 << 20;
/// The most boxes one camera may send for one frame (the batch run's limit,
/// `mvassoc_pipeline::run::MAX_BOXES_PER_VIEW`).
pub const MAX_BOXES: usize = mvassoc_pipeline::run::MAX_BOXES_PER_VIEW;

/// How far past the image a box may reach, in image sizes.
pub const MAX_BOX_EXTENT: f64 = 10.0;

/// One detection box of a frame message: corners in the pixels of
/// `image_size`, exactly as the detector gave them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxMessage {
    /// Left.
    pub x0: f64,
    /// Top.
    pub y0: f64,
    /// Right.
    pub x1: f64,
    /// Bottom (the feet).
    pub y1: f64,
    /// Detector confidence in [0, 1]; 1 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conf: Option<f64>,
}

/// Where a frame's image is, in the rig's object store.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageRef {
    /// The object's name, e.g. `C4/00001234.png`.
    pub object: String,
    /// SHA-256 of the object's bytes, hex.
    pub sha256: String,
}

/// One camera's frame (`mvassoc.<rig>.frames.C<n>`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameMessage {
    /// `mvassoc.frame/1`.
    pub schema: String,
    /// The rig.
    pub rig: String,
    /// 1-based camera number.
    pub camera: usize,
    /// The frame number (all cameras of a frame share it).
    pub frame: u32,
    /// When the frame was taken (RFC 3339), if the camera knows.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    /// `[width, height]` of the image the boxes are in.
    pub image_size: [u32; 2],
    /// The person boxes.
    pub boxes: Vec<BoxMessage>,
    /// The image, for the methods that need pixels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<ImageRef>,
}

/// The answer for one frame (`mvassoc.<rig>.identities`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IdentitiesMessage {
    /// `mvassoc.identities/1`.
    pub schema: String,
    /// The rig.
    pub rig: String,
    /// The frame number.
    pub frame: u32,
    /// Cameras whose message was part of the frame (1-based, ascending).
    pub cameras_present: Vec<usize>,
    /// Cameras that sent nothing for it within the wait.
    pub cameras_missing: Vec<usize>,
    /// The persons, exactly a frame record of `identities.json`.
    pub people: Vec<GlobalPerson>,
    /// From the arrival of the frame's last camera message (or the end of the
    /// wait) to publication, milliseconds.
    pub latency_ms: f64,
}

/// A frame message that passed validation.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraFrame {
    /// 1-based camera number.
    pub camera: usize,
    /// The frame number.
    pub frame: u32,
    /// The boxes, native pixels of the camera (as sent).
    pub boxes: Vec<PixelBox>,
    /// Each box's confidence.
    pub conf: Vec<f64>,
    /// The frame's image in the rig's object store, when the camera sent it.
    pub image: Option<ImageRef>,
    /// Each box's colours in that image (head, torso and legs,
    /// `mvassoc_pipeline::appearance::colours`), when `serve` read it; not
    /// part of the message.
    pub colours: Option<Vec<Option<mvassoc_pipeline::appearance::Colours>>>,
}

/// Reads and checks a frame message that arrived on `subject`. `sizes`: the
/// calibration's image size of each camera (0-based), which the message's
/// `image_size` must equal. The error is the one-line reason for the dead letter.
pub fn parse_frame(rig: &Rig, sizes: &[ImageSize], subject: &str, payload: &[u8]) -> Result<CameraFrame, String> {
    if payload.len() > MAX_FRAME_BYTES {
        return Err(format!("oversized: {} bytes, the limit is {MAX_FRAME_BYTES}", payload.len()));
    }
    let subject_camera =
        rig.camera_of_subject(subject).ok_or_else(|| format!("subject '{subject}' is not a frame subject of rig {rig} (mvassoc.{rig}.frames.C<n>)"))?;
    let m: FrameMessage = serde_json::from_slice(payload).map_err(|e| format!("malformed: {e}"))?;
    if m.schema != FRAME_SCHEMA {
        return Err(format!("schema '{}' is not {FRAME_SCHEMA}", m.schema));
    }
    if m.rig != rig.as_str() {
        return Err(format!("rig '{}' in a message on rig {rig}'s subject", m.rig));
    }
    if m.camera == 0 || m.camera > sizes.len() {
        return Err(format!("camera {} does not exist: rig {rig} has cameras 1..{}", m.camera, sizes.len()));
    }
    if m.camera != subject_camera {
        return Err(format!("camera {} in a message on subject {subject}", m.camera));
    }
    let size = sizes[m.camera - 1];
    if m.image_size != [size.width, size.height] {
        return Err(format!(
            "image_size {}x{} differs from camera {}'s calibration ({}x{})",
            m.image_size[0], m.image_size[1], m.camera, size.width, size.height
        ));
    }
    if m.boxes.len() > MAX_BOXES {
        return Err(format!("{} boxes, the limit is {MAX_BOXES} per camera and frame", m.boxes.len()));
    }
    let (w, h) = (size.width as f64, size.height as f64);
    let mut boxes = Vec::with_capacity(m.boxes.len());
    let mut conf = Vec::with_capacity(m.boxes.len());
    for (k, b) in m.boxes.iter().enumerate() {
        let v = [b.x0, b.y0, b.x1, b.y1];
        if v.iter().any(|x| !x.is_finite()) {
            return Err(format!("box {k}: a corner is not a finite number"));
        }
        if b.x1 < b.x0 || b.y1 < b.y0 {
            return Err(format!("box {k}: corners ({}, {}) - ({}, {}) are not top-left then bottom-right", b.x0, b.y0, b.x1, b.y1));
        }
        // A box may reach past the border (a person close to the camera or
        // half out of the image: WILDTRACK's annotations reach 2.4 image
        // heights), but it must cover part of the image and stay within
        // MAX_BOX_EXTENT image sizes of it.
        let (ex, ey) = (MAX_BOX_EXTENT * w, MAX_BOX_EXTENT * h);
        if b.x1 < -0.5 || b.y1 < -0.5 || b.x0 > w - 0.5 || b.y0 > h - 0.5 || b.x0 < -ex || b.y0 < -ey || b.x1 > w + ex || b.y1 > h + ey {
            return Err(format!("box {k}: ({}, {}) - ({}, {}) is beyond the {}x{} image", b.x0, b.y0, b.x1, b.y1, size.width, size.height));
        }
        let c = b.conf.unwrap_or(1.0);
        if !(0.0..=1.0).contains(&c) {
            return Err(format!("box {k}: conf {c} is not in [0, 1]"));
        }
        boxes.push(PixelBox { xmin: b.x0, ymin: b.y0, xmax: b.x1, ymax: b.y1 });
        conf.push(c);
    }
    if let Some(img) = &m.image {
        if img.sha256.len() != 64 || !img.sha256.bytes().all(|c| c.is_ascii_hexdigit()) {
            return Err(format!("image '{}': sha256 is not 64 hex digits", img.object));
        }
    }
    Ok(CameraFrame { camera: m.camera, frame: m.frame, boxes, conf, image: m.image, colours: None })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(camera: usize, body: &str) -> (String, Vec<u8>) {
        (format!("mvassoc.plaza.frames.C{camera}"), body.as_bytes().to_vec())
    }

    fn check(camera: usize, body: &str) -> Result<CameraFrame, String> {
        let rig = Rig::new("plaza").unwrap();
        let sizes = vec![ImageSize { width: 1920, height: 1080 }; 7];
        let (s, p) = msg(camera, body);
        parse_frame(&rig, &sizes, &s, &p)
    }

    const GOOD: &str = r#"{"schema": "mvassoc.frame/1", "rig": "plaza", "camera": 4, "frame": 1234,
        "time": "2026-12-18T12:00:00.000Z", "image_size": [1920, 1080],
        "boxes": [{"x0": 10.5, "y0": 20.0, "x1": 60.0, "y1": 180.25, "conf": 0.91}, {"x0": -20, "y0": 0, "x1": 30, "y1": 90}],
        "image": {"object": "C4/00001234.png", "sha256": "0000000000000000000000000000000000000000000000000000000000000000"}}"#;

    #[test]
    fn the_spec_example_is_read() {
        let f = check(4, GOOD).unwrap();
        assert_eq!((f.camera, f.frame), (4, 1234));
        assert_eq!(f.boxes[0], PixelBox { xmin: 10.5, ymin: 20.0, xmax: 60.0, ymax: 180.25 });
        assert_eq!(f.conf, vec![0.91, 1.0]);
    }

    #[test]
    fn each_fault_has_its_one_line_reason() {
        let cases: Vec<(usize, String, &str)> = vec![
            (4, "{not json".into(), "malformed:"),
            (4, GOOD.replace("mvassoc.frame/1", "mvassoc.frame/9"), "schema 'mvassoc.frame/9'"),
            (4, GOOD.replace("\"plaza\"", "\"other\""), "rig 'other'"),
            (9, GOOD.replace("\"camera\": 4", "\"camera\": 9"), "camera 9 does not exist: rig plaza has cameras 1..7"),
            (3, GOOD.to_string(), "camera 4 in a message on subject mvassoc.plaza.frames.C3"),
            (4, GOOD.replace("[1920, 1080]", "[1280, 720]"), "image_size 1280x720 differs"),
            (4, GOOD.replace("\"x1\": 60.0", "\"x1\": 5.0"), "box 0: corners"),
            (4, GOOD.replace("\"x0\": 10.5, \"y0\": 20.0, \"x1\": 60.0", "\"x0\": 5000, \"y0\": 20.0, \"x1\": 5100"), "box 0: (5000, 20) - (5100, 180.25) is beyond the 1920x1080 image"),
            (4, GOOD.replace("0.91", "1.5"), "box 0: conf 1.5"),
            (4, GOOD.replace("\"x0\": 10.5", "\"x_0\": 10.5"), "malformed: unknown field `x_0`"),
            (4, GOOD.replace("\"frame\": 1234", "\"frame\": -1"), "malformed:"),
            (4, GOOD.replace("\"sha256\": \"0000", "\"sha256\": \"zz00"), "sha256 is not 64 hex digits"),
        ];
        for (camera, body, want) in cases {
            let e = check(camera, &body).unwrap_err();
            assert!(e.contains(want), "{e:?} should contain {want:?}");
            assert!(!e.contains('\n'), "one line: {e:?}");
        }
        let big = format!("{{\"pad\": \"{}\"}}", "x".repeat(MAX_FRAME_BYTES));
        assert!(check(4, &big).unwrap_err().starts_with("oversized:"));
        let rig = Rig::new("plaza").unwrap();
        let e = parse_frame(&rig, &[ImageSize { width: 10, height: 10 }], "mvassoc.plaza.identities", b"{}").unwrap_err();
        assert!(e.contains("is not a frame subject"), "{e}");
    }
}
