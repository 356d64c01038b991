//! `mvassoc replay`: a dataset published as a live rig would publish it, one
//! frame message per camera and frame (docs/METHOD.md §10.5). It is the
//! demo's and the tests' camera, and the model for a rig's own adapter.

use crate::connect::{backoff, connect, ensure_frames, Connection};
use crate::names::Rig;
use crate::schema::{BoxMessage, FrameMessage, ImageRef, FRAME_SCHEMA};
use crate::worker::UPLOAD_CHUNK;
use async_nats::jetstream::object_store;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use anyhow::{Context, Result};
use async_nats::jetstream;
use async_nats::HeaderMap;
use mvassoc_geometry::{ImageSize, PixelBox};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// One camera's part of a frame.
#[derive(Clone, Debug)]
pub struct CameraBoxes {
    /// 1-based camera number.
    pub camera: usize,
    /// The boxes, native pixels.
    pub boxes: Vec<PixelBox>,
    /// Their confidences (`None`: annotation boxes, sent without `conf`).
    pub conf: Option<Vec<f64>>,
    /// The frame's image file, uploaded to the rig's object store and named
    /// in the message (`--images`).
    pub image: Option<std::path::PathBuf>,
}

/// What `replay` publishes.
pub struct ReplayConfig {
    /// The broker.
    pub connection: Connection,
    /// The rig.
    pub rig: Rig,
    /// Each camera's image size (0-based).
    pub sizes: Vec<ImageSize>,
    /// The frames in order: (frame number, its cameras).
    pub frames: Vec<(u32, Vec<CameraBoxes>)>,
    /// Frames per second to pace at; as fast as the broker takes them when `None`.
    pub fps: Option<f64>,
    /// Publish the sequence this many times, each pass with frame numbers
    /// after the last pass's (a long stream from a short dataset).
    pub repeat: u32,
}

/// The frame message of one camera and frame (`image`: its object, when uploaded).
pub fn frame_message(rig: &Rig, size: ImageSize, frame: u32, c: &CameraBoxes, image: Option<ImageRef>) -> FrameMessage {
    FrameMessage {
        schema: FRAME_SCHEMA.into(),
        rig: rig.to_string(),
        camera: c.camera,
        frame,
        time: None,
        image_size: [size.width, size.height],
        boxes: c
            .boxes
            .iter()
            .enumerate()
            .map(|(k, b)| BoxMessage { x0: b.xmin, y0: b.ymin, x1: b.xmax, y1: b.ymax, conf: c.conf.as_ref().map(|v| v[k]) })
            .collect(),
        image,
    }
}

/// Publishes every frame; returns the number of messages the broker stored.
pub fn replay(cfg: ReplayConfig) -> Result<u64> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    rt.block_on(run(cfg))
}

/// Uploads every image the frames name to the rig's object store
/// (`mvassoc_<rig>_images`), each once, as `C<n>/<file name>`; returns each
/// file's reference for the messages.
async fn upload_images(js: &jetstream::Context, cfg: &ReplayConfig) -> Result<HashMap<std::path::PathBuf, ImageRef>> {
    let mut refs = HashMap::new();
    let paths: Vec<(usize, &std::path::PathBuf)> =
        cfg.frames.iter().flat_map(|(_, cams)| cams.iter().filter_map(|c| c.image.as_ref().map(|p| (c.camera, p)))).collect();
    if paths.is_empty() {
        return Ok(refs);
    }
    let bucket = cfg.rig.images_bucket();
    let store = crate::worker::store(js, &bucket).await?;
    for (camera, path) in paths {
        if refs.contains_key(path) {
            continue;
        }
        let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read the image", path.display()))?;
        let name = format!("C{camera}/{}", path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned()));
        let image = put_image(&store, &name, &bytes).await.with_context(|| path.display().to_string())?;
        refs.insert(path.clone(), image);
    }
    eprintln!("replay {}: {} images in {bucket}", cfg.rig, refs.len());
    Ok(refs)
}

/// Stores one frame's image in the rig's object store as `name`; its
/// reference for the frame message (the name and the bytes' SHA-256).
pub(crate) async fn put_image(store: &object_store::ObjectStore, name: &str, bytes: &[u8]) -> Result<ImageRef> {
    let meta = object_store::ObjectMetadata { name: name.to_string(), chunk_size: Some(UPLOAD_CHUNK), ..Default::default() };
    store.put(meta, &mut &bytes[..]).await.map_err(|e| anyhow::anyhow!("uploading {name}: {e}"))?;
    Ok(ImageRef { object: name.to_string(), sha256: mvassoc_pipeline::cache::hex(&Sha256::digest(bytes)) })
}

/// Acknowledgements in flight at most (the broker stores in arrival order;
/// a window keeps the link busy without waiting for each).
const WINDOW: usize = 256;

async fn run(cfg: ReplayConfig) -> Result<u64> {
    let client = connect(&cfg.connection).await?;
    let js = jetstream::new(client);
    ensure_frames(&js, &cfg.rig).await?;
    let images = upload_images(&js, &cfg).await?;
    // Every message, in publication order: (subject, id, body).
    let span = cfg.frames.iter().map(|f| f.0).max().map_or(0, |m| m + 1);
    let mut messages = Vec::new();
    let mut frame_of = Vec::new();
    for pass in 0..cfg.repeat.max(1) {
        for (k, (frame, cams)) in cfg.frames.iter().enumerate() {
            let n = frame.checked_add(pass.checked_mul(span).context("--repeat: frame numbers beyond 2^32")?).context("--repeat: frame numbers beyond 2^32")?;
            for c in cams {
                let image = c.image.as_ref().map(|p| images[p].clone());
                let m = frame_message(&cfg.rig, cfg.sizes[c.camera - 1], n, c, image);
                messages.push((cfg.rig.frames_subject(c.camera), cfg.rig.frame_msg_id(c.camera, n), serde_json::to_vec(&m)?));
                frame_of.push(pass as usize * cfg.frames.len() + k);
            }
        }
    }
    let start = Instant::now();
    let mut next = 0;
    let mut acks: VecDeque<(usize, jetstream::context::PublishAckFuture)> = VecDeque::new();
    let mut stored = 0u64;
    let mut attempt = 0;
    while next < messages.len() || !acks.is_empty() {
        let mut failed = None;
        if next < messages.len() && acks.len() < WINDOW {
            if let Some(fps) = cfg.fps {
                let due = start + Duration::from_secs_f64(frame_of[next] as f64 / fps);
                tokio::time::sleep_until(due.into()).await;
            }
            let (subject, id, body) = &messages[next];
            let mut h = HeaderMap::new();
            h.insert("Nats-Msg-Id", id.as_str());
            match js.publish_with_headers(subject.clone(), h, body.clone().into()).await {
                Ok(ack) => {
                    acks.push_back((next, ack));
                    next += 1;
                }
                Err(e) => failed = Some((next, e.to_string())),
            }
        } else if let Some((k, ack)) = acks.pop_front() {
            match ack.await {
                Ok(_) => {
                    stored += 1;
                    attempt = 0;
                }
                Err(e) => failed = Some((k, e.to_string())),
            }
        }
        if let Some((k, e)) = failed {
            // Send again from the first message not known stored; the stream
            // drops the ones it already has by their ids.
            eprintln!("replay {}: {e}; sending again from message {k}", cfg.rig);
            let first = acks.iter().map(|a| a.0).chain([k]).min().unwrap_or(k);
            acks.clear();
            next = first;
            backoff(attempt).await;
            attempt += 1;
        }
    }
    Ok(stored)
}

/// Publishes one message to a JetStream subject and waits until it is stored
/// (a camera adapter's smallest building block; the tests send malformed
/// messages with it). `msg_id`: the `Nats-Msg-Id` header, when given.
pub fn publish(connection: &Connection, subject: &str, msg_id: Option<&str>, payload: Vec<u8>) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async {
        let js = jetstream::new(connect(connection).await?);
        let mut h = HeaderMap::new();
        if let Some(id) = msg_id {
            h.insert("Nats-Msg-Id", id);
        }
        let ack = js.publish_with_headers(subject.to_string(), h, payload.into()).await.map_err(|e| anyhow::anyhow!("publishing to {subject}: {e}"))?;
        ack.await.map_err(|e| anyhow::anyhow!("publishing to {subject}: {e}"))?;
        Ok(())
    })
}
