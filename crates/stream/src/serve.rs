//! `mvassoc serve`: the associator of one rig (docs/METHOD.md §10.4).
//!
//! It reads the rig's frame stream in storage order through a durable pull
//! consumer, assembles frames ([`crate::assemble`]), associates each with the
//! online engine ([`OnlineAssociator`]) and publishes one identities message
//! per frame with the message id `<rig>/<frame>`.
//!
//! **Exactly once.** The checkpoint (key `checkpoint` of the rig's key-value
//! bucket) holds the whole state — assembler, tracker, geometry, history — and
//! the stream sequence of the first message it has not seen. It is written
//! every `checkpoint_every` frames, after every frame closed by the clock and
//! at shutdown, always after the identities it covers were stored. A
//! restarted service reads it and consumes again from that sequence: the
//! frames it answers a second time are the same frames with the same answer
//! (everything is a function of the messages in storage order), and the
//! identities stream drops them as duplicates by message id.

use crate::assemble::{Assembled, Assembler};
use crate::connect::{backoff, connect, ensure_rig, Connection};
use crate::names::Rig;
use crate::schema::{parse_frame, IdentitiesMessage, IDENTITIES_SCHEMA};
use anyhow::{Context, Result};
use async_nats::jetstream::{self, consumer, object_store};
use async_nats::HeaderMap;
use futures::{FutureExt, StreamExt};
use mvassoc_correspondence::Correspondence;
use mvassoc_datasets::CameraIndex;
use mvassoc_geometry::{Camera, ImageSize, PixelBox, Resize};
use mvassoc_pipeline::matching::grown;
use mvassoc_pipeline::online::{FusedOptions, FusedState, OnlineAssociator, OnlineOptions, OnlineState, PairEvidence};
use mvassoc_pipeline::pair::PairGeometry;
use mvassoc_pipeline::remote::{FrameJob, JobPair, JobView, FRAME_JOB_SCHEMA};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::{HashMap, HashSet, VecDeque};
use std::time::{Duration, Instant};

/// What `serve` runs.
pub struct ServeConfig {
    /// The broker.
    pub connection: Connection,
    /// The rig.
    pub rig: Rig,
    /// Its cameras (0-based order, native resolution).
    pub cameras: Vec<Camera>,
    /// The camera pairs that give evidence.
    pub pairs: Vec<(CameraIndex, CameraIndex)>,
    /// The online association's options.
    pub online: OnlineOptions,
    /// How long a frame waits for its cameras after the first one, ms.
    pub max_wait_ms: u64,
    /// Checkpoint every this many frames.
    pub checkpoint_every: u64,
    /// Start afresh: discard a checkpoint and consume the stream from its start.
    pub reset: bool,
    /// Stop (with a checkpoint) after answering this many frames in this run.
    pub stop_after: Option<u64>,
    /// `fused`: the workers match each frame, the engine fuses; `None`: `geometric`.
    pub fused: Option<FusedServe>,
    /// `--detect`: the boxes come from this detector run on each camera's
    /// image (from the rig's object store), not from the message.
    pub detector: Option<Box<dyn FrameDetector>>,
    /// Give the tracker each box's colours, read from the frame's image when
    /// the message names one (docs/METHOD.md §9.2); a frame without a
    /// readable image is tracked by position alone, as before.
    pub appearance: bool,
}

/// A person detector that `serve --detect` runs on each frame message's
/// image (docs/METHOD.md §10.4): the message's own boxes are replaced by what
/// it finds there. The boxes must be a function of the image alone, so that a
/// restarted service finds the same ones.
pub trait FrameDetector: Send + Sync {
    /// Everything the boxes depend on besides the image (model files,
    /// settings); part of the checkpoint's fingerprint.
    fn fingerprint(&self) -> String;
    /// The persons in one image: boxes in its pixels and their confidences
    /// in [0, 1]; the error is one line.
    fn detect(&self, image: &image::RgbImage) -> Result<Vec<(PixelBox, f64)>, String>;
}

/// What `serve --method fused` runs with (docs/METHOD.md §10.4): each
/// assembled frame becomes a frame job for the workers (its cameras' images
/// from the rig's object store), several frames are out at once, and they
/// are answered in frame order as their results come back.
pub struct FusedServe {
    /// M5's evidence online.
    pub options: FusedOptions,
    /// Each pair of [`ServeConfig::pairs`] at working resolution, in that order.
    pub geometries: Vec<PairGeometry>,
    /// The matcher's fingerprint and input conversion, as a job names it
    /// (the workers must run this matcher).
    pub matcher: String,
    /// The working resolution.
    pub size: ImageSize,
    /// Frames whose matching may be out with the workers at once.
    pub in_flight: usize,
}

/// The checkpoint's schema version (2: the tracks' colours are stripe
/// histograms, `mvassoc_assoc::appearance::Colours`).
const CHECKPOINT_VERSION: u32 = 2;
/// The key of the checkpoint in the rig's bucket.
const CHECKPOINT_KEY: &str = "checkpoint";
/// A frame closed by the clock waits this much past its deadline, so that a
/// message the broker stored just before it has been delivered.
const CLOCK_GRACE_MS: i64 = 50;

#[derive(Serialize, Deserialize)]
struct Checkpoint {
    version: u32,
    /// What the state was computed with (calibration, pairs, options).
    fingerprint: String,
    /// The stream sequence of the first message not yet taken in.
    next_seq: u64,
    /// Frames answered so far.
    answered: u64,
    assembler: Assembler,
    online: OnlineState,
    /// `fused`: frames assembled and waiting for their matching (their jobs
    /// are sent again on restart; a stored result is reused).
    #[serde(default)]
    queue: Vec<Assembled>,
    /// `fused`: the object of the rig's fused store that holds the engine's
    /// fused state of this moment ([`FusedState`], CBOR).
    #[serde(default)]
    fused: Option<String>,
}

/// The checkpoint stored in `bucket`, if it was written by this version of
/// `serve` for the same calibration, pairs and options (`fingerprint`).
fn parse_checkpoint(bytes: &[u8], bucket: &str, fingerprint: &str) -> anyhow::Result<Checkpoint> {
    // The version first: an older checkpoint's fields need not parse as today's.
    #[derive(serde::Deserialize)]
    struct Version {
        version: u32,
    }
    if let Ok(Version { version }) = serde_json::from_slice::<Version>(bytes) {
        anyhow::ensure!(
            version == CHECKPOINT_VERSION,
            "the checkpoint in {bucket} was written by another version of serve (checkpoint format {version}, this one reads {CHECKPOINT_VERSION}); start with --reset to discard it"
        );
    }
    let c: Checkpoint = serde_json::from_slice(bytes).map_err(|e| anyhow::anyhow!("the checkpoint in {bucket} cannot be read ({e}); start with --reset to discard it"))?;
    anyhow::ensure!(
        c.fingerprint == fingerprint,
        "the checkpoint in {bucket} was written with another calibration, camera pairs or options; start with --reset to discard it"
    );
    Ok(c)
}

/// A frame assembled and not yet answered, and its job with the workers.
struct Queued {
    frame: Assembled,
    job: Option<SentJob>,
}

/// A frame's job: its hash and, per pair of the job, the associator's pair.
struct SentJob {
    hash: String,
    pairs: Vec<usize>,
}

/// What `fused` needs at run time: the workers' results and their notices.
struct FusedRun {
    cfg: FusedServe,
    results: object_store::ObjectStore,
    states: object_store::ObjectStore,
    notices: async_nats::Subscriber,
    /// Jobs whose result a notice announced.
    ready: HashSet<String>,
    /// The fused state object the last checkpoint names.
    last_state: Option<String>,
    /// When the front frame's result was last looked for.
    last_look: Instant,
}

/// A digest of everything the answers depend on besides the messages.
fn fingerprint(cfg: &ServeConfig) -> String {
    let mut h = Sha256::new();
    for c in &cfg.cameras {
        h.update(format!("{:?}|{:?}|{:?}|{:?}|{:?};", c.k, c.r, c.t, c.size, c.distortion).as_bytes());
    }
    h.update(format!("{:?}|{:?}|{}", cfg.pairs, cfg.online, cfg.max_wait_ms).as_bytes());
    if let Some(d) = &cfg.detector {
        h.update(format!("|detect|{}", d.fingerprint()).as_bytes());
    }
    if cfg.appearance {
        h.update(b"|appearance");
    }
    if let Some(f) = &cfg.fused {
        h.update(format!("|fused|{:?}|{}|{}", f.options, f.matcher, f.size).as_bytes());
        for g in &f.geometries {
            h.update(format!("{:?}|{}", g.h_ab.row_major(), g.plane_height).as_bytes());
        }
    }
    mvassoc_pipeline::cache::hex(&h.finalize())
}

struct Service {
    cfg: ServeConfig,
    js: jetstream::Context,
    kv: jetstream::kv::Store,
    engine: OnlineAssociator,
    assembler: Assembler,
    sizes: Vec<ImageSize>,
    next_seq: u64,
    answered: u64,
    answered_this_run: u64,
    /// Local arrival time of each open frame's latest message (latency only).
    arrival: HashMap<u32, Instant>,
    fingerprint: String,
    /// Frames assembled and not yet answered (`fused`; empty for `geometric`).
    queue: VecDeque<Queued>,
    fused: Option<FusedRun>,
    /// `--detect` and the colours: the rig's image store, opened at the
    /// first image (the cameras create it; the service only reads).
    images: Option<object_store::ObjectStore>,
    /// Whether the log already said that a frame's image could not be read
    /// for its colours (said once: every frame after it may say the same).
    warned_no_colours: bool,
}

/// Runs the service until it is stopped (SIGINT/SIGTERM: a checkpoint, then
/// exit) or `stop_after` frames are answered.
pub fn serve(cfg: ServeConfig) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().context("starting the async runtime")?;
    rt.block_on(run(cfg))
}

async fn run(mut cfg: ServeConfig) -> Result<()> {
    let client = connect(&cfg.connection).await?;
    let js = jetstream::new(client.clone());
    ensure_rig(&js, &cfg.rig).await?;
    let kv = js.get_key_value(cfg.rig.state_bucket()).await.map_err(|e| anyhow::anyhow!("bucket {}: {e}", cfg.rig.state_bucket()))?;
    let mut engine = OnlineAssociator::new(cfg.cameras.clone(), &cfg.pairs, cfg.online)?;
    if let Some(f) = &cfg.fused {
        anyhow::ensure!(f.geometries.len() == cfg.pairs.len(), "fused: {} pair geometries for {} pairs", f.geometries.len(), cfg.pairs.len());
        engine = engine.with_fused(f.options);
    }
    let mut assembler = Assembler::new(cfg.cameras.len(), cfg.max_wait_ms);
    let fp = fingerprint(&cfg);
    let (mut next_seq, mut answered) = (1, 0);
    let mut fused = match cfg.fused.is_some() {
        true => {
            crate::worker::ensure_jobs(&js).await?;
            Some((
                crate::worker::store(&js, crate::worker::RESULTS_STORE).await?,
                crate::worker::store(&js, &cfg.rig.fused_bucket()).await?,
                client.subscribe("mvassoc.results.>").await.map_err(|e| anyhow::anyhow!("subscribing to the workers' results: {e}"))?,
            ))
        }
        false => None,
    };
    let mut queue = Vec::new();
    let mut last_state = None;
    let stored = kv.get(CHECKPOINT_KEY).await.map_err(|e| anyhow::anyhow!("reading the checkpoint from {}: {e}", cfg.rig.state_bucket()))?;
    match stored {
        Some(bytes) if !cfg.reset => {
            let c = parse_checkpoint(&bytes, &cfg.rig.state_bucket(), &fp)?;
            engine.restore(c.online)?;
            if let (Some(name), Some((_, states, _))) = (&c.fused, &fused) {
                let bytes = crate::worker::read_object(states, name)
                    .await?
                    .with_context(|| format!("the checkpoint's fused state {name} is not in {}; start with --reset", cfg.rig.fused_bucket()))?;
                let state: FusedState = ciborium::from_reader(bytes.as_slice())
                    .map_err(|e| anyhow::anyhow!("the fused state {name} in {} cannot be read ({e}); start with --reset", cfg.rig.fused_bucket()))?;
                engine.restore_fused(state)?;
                last_state = Some(name.clone());
            }
            assembler = c.assembler;
            queue = c.queue;
            (next_seq, answered) = (c.next_seq, c.answered);
            eprintln!("serve {}: continuing after {answered} frames from stream sequence {next_seq}", cfg.rig);
        }
        _ => eprintln!("serve {}: starting afresh", cfg.rig),
    }
    let sizes = cfg.cameras.iter().map(|c| c.size).collect();
    let fused = match (cfg.fused.take(), fused.take()) {
        (Some(f), Some((results, states, notices))) => {
            Some(FusedRun { cfg: f, results, states, notices, ready: HashSet::new(), last_state, last_look: Instant::now() })
        }
        _ => None,
    };
    let mut s = Service {
        cfg,
        js,
        kv,
        engine,
        assembler,
        sizes,
        next_seq,
        answered,
        answered_this_run: 0,
        arrival: HashMap::new(),
        fingerprint: fp,
        queue: VecDeque::new(),
        fused,
        images: None,
        warned_no_colours: false,
    };
    // Frames that were waiting for their matching: their jobs again.
    for f in queue {
        s.enqueue(f).await?;
    }
    s.drain(false).await?;
    s.consume().await
}

impl Service {
    /// The durable consumer `serve`, (re)created to deliver from `next_seq`.
    async fn consumer(&self) -> Result<consumer::PullConsumer> {
        let stream = self.js.get_stream(self.cfg.rig.frames_stream()).await.map_err(|e| anyhow::anyhow!("stream {}: {e}", self.cfg.rig.frames_stream()))?;
        let _ = stream.delete_consumer("serve").await;
        stream
            .create_consumer(consumer::pull::Config {
                durable_name: Some("serve".into()),
                deliver_policy: consumer::DeliverPolicy::ByStartSequence { start_sequence: self.next_seq },
                // Progress is the checkpoint's sequence, stored with the state
                // it belongs to; the consumer is the cursor.
                ack_policy: consumer::AckPolicy::None,
                ..Default::default()
            })
            .await
            .map_err(|e| anyhow::anyhow!("consumer on {}: {e}", self.cfg.rig.frames_stream()))
    }

    async fn consume(&mut self) -> Result<()> {
        let mut stop = Box::pin(shutdown());
        let mut attempt = 0;
        'connect: loop {
            let consumer = match self.consumer().await {
                Ok(c) => c,
                Err(e) => {
                    tracing::warn!("{e}");
                    eprintln!("serve {}: {e}; retrying", self.cfg.rig);
                    backoff(attempt).await;
                    attempt += 1;
                    continue;
                }
            };
            eprintln!("serve {}: consuming {} from stream sequence {}", self.cfg.rig, self.cfg.rig.frames_wildcard(), self.next_seq);
            let mut fresh = true;
            loop {
                if self.queue_full() {
                    // The workers are behind: take no more frames until one is answered.
                    tokio::select! {
                        _ = self.wait_for_result(Duration::from_millis(500)) => {}
                        _ = &mut stop => return self.stopped().await,
                    }
                    self.drain(true).await?;
                    if self.done() {
                        self.checkpoint().await;
                        return Ok(());
                    }
                    continue;
                }
                let batch = tokio::select! {
                    b = consumer.fetch().max_messages(self.batch_len()).expires(Duration::from_millis(50)).messages() => b,
                    _ = &mut stop => return self.stopped().await,
                };
                let mut batch = match batch {
                    Ok(b) => b,
                    Err(e) => {
                        eprintln!("serve {}: fetching: {e}; reconnecting", self.cfg.rig);
                        backoff(attempt).await;
                        attempt += 1;
                        continue 'connect;
                    }
                };
                let mut got = 0;
                while let Some(m) = batch.next().await {
                    let m = match m {
                        Ok(m) => m,
                        Err(e) => {
                            eprintln!("serve {}: receiving: {e}; reconnecting", self.cfg.rig);
                            backoff(attempt).await;
                            attempt += 1;
                            continue 'connect;
                        }
                    };
                    let (seq, ms) = match m.info() {
                        Ok(i) => (i.stream_sequence, (i.published.unix_timestamp_nanos() / 1_000_000) as i64),
                        Err(e) => anyhow::bail!("a message without JetStream metadata: {e}"),
                    };
                    if seq < self.next_seq {
                        continue;
                    }
                    if seq > self.next_seq && !fresh {
                        // Messages went missing in flight (a broker restart):
                        // deliver again from the first one not taken in.
                        eprintln!("serve {}: expected stream sequence {}, got {seq}; consuming again from {}", self.cfg.rig, self.next_seq, self.next_seq);
                        continue 'connect;
                    }
                    // The first message after (re)creating may be past next_seq
                    // when the stream's limits removed older ones.
                    fresh = false;
                    attempt = 0;
                    got += 1;
                    self.next_seq = seq + 1;
                    self.take(&m.subject, m.headers.as_ref(), &m.payload, seq, ms).await?;
                    if self.done() {
                        self.checkpoint().await;
                        return Ok(());
                    }

                }
                self.drain(false).await?;
                if got == 0 {
                    // Caught up: the clock closes frames whose wait has passed.
                    let now = (time_now_ms()) - CLOCK_GRACE_MS;
                    let closed = self.assembler.tick(now);
                    if !closed.is_empty() {
                        for f in closed {
                            self.enqueue(f).await?;
                        }
                        // A decision of the clock is not in the messages: keep it.
                        self.checkpoint().await;
                        self.drain(false).await?;
                    }
                    if !self.queue.is_empty() {
                        tokio::select! {
                            _ = self.wait_for_result(Duration::from_millis(200)) => {}
                            _ = &mut stop => return self.stopped().await,
                        }
                        self.drain(true).await?;
                    }
                }
                if self.done() {
                    self.checkpoint().await;
                    return Ok(());
                }
            }
        }
    }

    /// SIGINT or SIGTERM: a checkpoint, then exit.
    async fn stopped(&mut self) -> Result<()> {
        self.checkpoint().await;
        eprintln!("serve {}: stopped after {} frames", self.cfg.rig, self.answered);
        Ok(())
    }

    fn done(&self) -> bool {
        self.cfg.stop_after.is_some_and(|n| self.answered_this_run >= n)
    }

    /// One message from the frame stream.
    async fn take(&mut self, subject: &str, headers: Option<&HeaderMap>, payload: &[u8], seq: u64, ms: i64) -> Result<()> {
        // Latency counts from here: the detector's time is part of it.
        let arrived = Instant::now();
        let mut parsed = parse_frame(&self.cfg.rig, &self.sizes, subject, payload);
        if let Ok(f) = &mut parsed {
            if let Err(reason) = self.look(f).await? {
                parsed = Err(reason);
            }
        }
        let offered = match parsed {
            Ok(f) => {
                let frame = f.frame;
                let r = self.assembler.offer(f, ms);
                if r.is_ok() {
                    self.arrival.insert(frame, arrived);
                }
                r
            }
            Err(e) => Err(e),
        };
        match offered {
            Ok(closed) => {
                // All of them queued before any is answered: a checkpoint
                // between two would have the second neither open nor queued.
                for f in closed {
                    self.enqueue(f).await?;
                }
                self.drain(false).await?;
            }
            Err(reason) => self.dead_letter(subject, headers, seq, &reason).await,
        }
        Ok(())
    }

    /// What `serve` takes from a frame's image: `--detect` replaces the
    /// frame's boxes by the detector's there, and with `appearance` the
    /// boxes' colours are read there. The inner error is the dead letter's
    /// reason, for `--detect` only (no image, not in the store, not its
    /// sha256, not decodable, not the calibration's size: the boxes cannot
    /// be had); for the colours alone such a frame is tracked by position.
    /// The outer error is a broker that stays away.
    async fn look(&mut self, f: &mut crate::schema::CameraFrame) -> Result<Result<(), String>> {
        let detect = self.cfg.detector.is_some();
        if !(detect || self.cfg.appearance && f.image.is_some()) {
            return Ok(Ok(()));
        }
        let img = match self.image(f).await? {
            Ok(img) => img,
            Err(reason) if detect => return Ok(Err(reason)),
            Err(reason) => {
                if !std::mem::replace(&mut self.warned_no_colours, true) {
                    eprintln!("serve {}: {reason}; such frames are tracked by position alone (said once)", self.cfg.rig);
                }
                return Ok(Ok(()));
            }
        };
        if let Some(det) = &self.cfg.detector {
            // The detector takes the CPU for a while: the runtime's other tasks
            // (the client's pings) move to another thread meanwhile.
            let found = match tokio::task::block_in_place(|| det.detect(&img)) {
                Ok(v) => v,
                Err(e) => return Ok(Err(format!("image {}: detector: {e}", f.image.as_ref().map_or("", |r| r.object.as_str())))),
            };
            f.boxes = found.iter().map(|d| d.0).collect();
            f.conf = found.iter().map(|d| d.1).collect();
        }
        if self.cfg.appearance {
            f.colours = Some(f.boxes.iter().map(|b| mvassoc_pipeline::appearance::colours(&img, b)).collect());
        }
        Ok(Ok(()))
    }

    /// The image a frame message names, from the rig's object store, checked
    /// against the message's sha256 and the calibration's size.
    async fn image(&mut self, f: &crate::schema::CameraFrame) -> Result<Result<image::RgbImage, String>> {
        let Some(r) = &f.image else {
            return Ok(Err("no image: serve --detect finds the boxes in the frame's image, which the message must name (replay --images)".into()));
        };
        if self.images.is_none() {
            let bucket = self.cfg.rig.images_bucket();
            let what = format!("serve {}: opening the object store {bucket}", self.cfg.rig);
            let js = &self.js;
            let opened = crate::worker::retrying(&what, || async {
                match js.get_stream(format!("OBJ_{bucket}")).await {
                    Ok(_) => js.get_object_store(&bucket).await.map(Some).map_err(|e| anyhow::anyhow!("{e}")),
                    Err(e) if matches!(e.kind(), jetstream::context::GetStreamErrorKind::JetStream(j) if j.error_code() == jetstream::ErrorCode::STREAM_NOT_FOUND) => Ok(None),
                    Err(e) => Err(anyhow::anyhow!("{e}")),
                }
            })
            .await?;
            match opened {
                Some(s) => self.images = Some(s),
                None => return Ok(Err(format!("image {}: the rig has no object store {bucket} (the camera stores its images there first)", r.object))),
            }
        }
        let store = self.images.as_ref().expect("opened above");
        let what = format!("serve {}: reading image {}", self.cfg.rig, r.object);
        let Some(bytes) = crate::worker::retrying(&what, || crate::worker::read_object(store, &r.object)).await? else {
            return Ok(Err(format!("image {} is not in {}", r.object, self.cfg.rig.images_bucket())));
        };
        if mvassoc_pipeline::cache::hex(&Sha256::digest(&bytes)) != r.sha256 {
            return Ok(Err(format!("image {}: its bytes do not have the message's sha256", r.object)));
        }
        let img = match image::load_from_memory(&bytes) {
            Ok(i) => i.to_rgb8(),
            Err(e) => return Ok(Err(format!("image {}: cannot decode ({e})", r.object))),
        };
        let size = self.sizes[f.camera - 1];
        if (img.width(), img.height()) != (size.width, size.height) {
            return Ok(Err(format!("image {} is {}x{}, camera {}'s calibration {}x{}", r.object, img.width(), img.height(), f.camera, size.width, size.height)));
        }
        Ok(Ok(img))
    }

    /// Messages fetched at once: many for `geometric`; for `fused` about one
    /// frame's, so that the frames out with the workers stay near `in_flight`,
    /// and for `--detect`, whose messages take a while each.
    fn batch_len(&self) -> usize {
        match self.fused.is_some() || self.cfg.detector.is_some() {
            true => self.cfg.cameras.len().max(1),
            false => 512,
        }
    }

    fn queue_full(&self) -> bool {
        self.fused.as_ref().is_some_and(|f| self.queue.len() >= f.cfg.in_flight.max(1))
    }

    /// Queues an assembled frame behind the frames before it (`fused`: its
    /// job sent to the workers); [`Self::drain`] answers it.
    async fn enqueue(&mut self, f: Assembled) -> Result<()> {
        let job = match self.fused.is_some() {
            true => self.send_job(&f).await?,
            false => None,
        };
        self.queue.push_back(Queued { frame: f, job });
        Ok(())
    }

    /// Per camera (0-based), its boxes at working resolution (`None`: absent).
    fn working_boxes(&self, f: &Assembled, size: ImageSize) -> Vec<Option<Vec<PixelBox>>> {
        f.boxes()
            .into_iter()
            .zip(&self.cfg.cameras)
            .map(|(b, cam)| b.map(|b| b.iter().map(|x| Resize::new(cam.size, size).apply_box(x)).collect()))
            .collect()
    }

    /// The frame's job: every pair whose two cameras sent boxes and an image
    /// (`None`: no such pair).
    async fn send_job(&mut self, f: &Assembled) -> Result<Option<SentJob>> {
        let fr = self.fused.as_ref().expect("fused");
        let boxes = self.working_boxes(f, fr.cfg.size);
        let image = |c: usize| f.images.get(c).and_then(Option::as_ref);
        let mut pairs = Vec::new();
        let mut cams = std::collections::BTreeSet::new();
        for (k, &(a, b)) in self.cfg.pairs.iter().enumerate() {
            if boxes[a.0].is_some() && boxes[b.0].is_some() && image(a.0).is_some() && image(b.0).is_some() {
                pairs.push(k);
                cams.extend([a.0, b.0]);
            }
        }
        if pairs.is_empty() {
            return Ok(None);
        }
        let job = FrameJob {
            schema: FRAME_JOB_SCHEMA.into(),
            matcher: fr.cfg.matcher.clone(),
            store: self.cfg.rig.images_bucket(),
            size: [fr.cfg.size.width, fr.cfg.size.height],
            frame: f.frame,
            views: cams
                .iter()
                .map(|&c| {
                    let i = image(c).expect("a pair's cameras have images");
                    JobView { camera: c + 1, object: i.object.clone(), sha256: i.sha256.clone() }
                })
                .collect(),
            pairs: pairs
                .iter()
                .map(|&k| {
                    let (a, b) = self.cfg.pairs[k];
                    let (ba, bb) = (grown(boxes[a.0].as_ref().expect("present")), grown(boxes[b.0].as_ref().expect("present")));
                    JobPair::of(&fr.cfg.geometries[k], Some((&ba, &bb)))
                })
                .collect(),
        };
        let (hash, stored) = crate::worker::send_job(&self.js, &fr.results, &job).await?;
        let fr = self.fused.as_mut().expect("fused");
        if stored {
            fr.ready.insert(hash.clone());
        }
        Ok(Some(SentJob { hash, pairs }))
    }

    /// Waits at most `limit` for a notice that a worker stored a result.
    async fn wait_for_result(&mut self, limit: Duration) {
        let Some(fr) = self.fused.as_mut() else { return };
        if let Ok(Some(m)) = tokio::time::timeout(limit, fr.notices.next()).await {
            if let Some(h) = m.subject.strip_prefix("mvassoc.results.") {
                fr.ready.insert(h.to_string());
            }
        }
    }

    /// Answers the queued frames, in order, while the front one's result is
    /// in. `look`: look for the front's result in the store even without a
    /// notice (a notice can be lost to a reconnection).
    async fn drain(&mut self, look: bool) -> Result<()> {
        loop {
            if let Some(fr) = self.fused.as_mut() {
                while let Some(Some(m)) = fr.notices.next().now_or_never() {
                    if let Some(h) = m.subject.strip_prefix("mvassoc.results.") {
                        fr.ready.insert(h.to_string());
                    }
                }
            }
            let Some(front) = self.queue.front() else { return Ok(()) };
            let result = match (&front.job, self.fused.as_mut()) {
                (None, _) | (_, None) => None,
                (Some(job), Some(fr)) => {
                    let due = look && fr.last_look.elapsed() >= Duration::from_millis(200);
                    if !fr.ready.contains(&job.hash) && !due {
                        return Ok(());
                    }
                    fr.last_look = Instant::now();
                    match crate::worker::stored_result(&fr.results, &job.hash, job.pairs.len()).await? {
                        Some(r) => {
                            fr.ready.remove(&job.hash);
                            Some(r)
                        }
                        None => {
                            fr.ready.remove(&job.hash);
                            return Ok(());
                        }
                    }
                }
            };
            let q = self.queue.pop_front().expect("the front exists");
            let evidence = match self.fused.is_some() {
                true => Some(self.evidence(&q, result)?),
                false => None,
            };
            self.answer(q.frame, evidence).await?;
            if self.done() {
                return Ok(());
            }
        }
    }

    /// Each pair's evidence for a frame whose matching is back: the pairs of
    /// its job from their correspondences, a pair whose cameras sent boxes
    /// but no image without correspondences, an absent pair `None`.
    fn evidence(&self, q: &Queued, result: Option<Vec<Vec<Correspondence>>>) -> Result<Vec<Option<PairEvidence>>> {
        let fr = self.fused.as_ref().expect("fused");
        let boxes = self.working_boxes(&q.frame, fr.cfg.size);
        let mut corrs: HashMap<usize, Vec<Correspondence>> = HashMap::new();
        if let (Some(job), Some(r)) = (&q.job, result) {
            anyhow::ensure!(r.len() == job.pairs.len(), "result {}: {} pairs, the job has {}", job.hash, r.len(), job.pairs.len());
            corrs.extend(job.pairs.iter().copied().zip(r));
        }
        Ok(self
            .cfg
            .pairs
            .iter()
            .enumerate()
            .map(|(k, &(a, b))| {
                let (ba, bb) = (boxes[a.0].clone()?, boxes[b.0].clone()?);
                Some(match corrs.get(&k) {
                    Some(c) => PairEvidence::of(&fr.cfg.geometries[k], ba, bb, c),
                    None => PairEvidence::empty(ba, bb),
                })
            })
            .collect())
    }

    /// Associates a frame (`fused`: with its evidence) and publishes its
    /// identities (retrying until stored); checkpoints every `checkpoint_every` frames.
    async fn answer(&mut self, f: Assembled, evidence: Option<Vec<Option<PairEvidence>>>) -> Result<()> {
        let out = self.engine.step_seen(f.frame, &f.boxes(), evidence, f.frame_colours().as_ref())?;
        let since = self.arrival.remove(&f.frame).filter(|_| !f.timed_out).unwrap_or_else(Instant::now);
        // Frames answered before this one can no longer get messages.
        self.arrival.retain(|&k, _| k > f.frame);
        let msg = IdentitiesMessage {
            schema: IDENTITIES_SCHEMA.into(),
            rig: self.cfg.rig.to_string(),
            frame: f.frame,
            cameras_present: f.present(),
            cameras_missing: f.missing(),
            people: out.identity.people,
            latency_ms: since.elapsed().as_secs_f64() * 1e3,
        };
        let body = serde_json::to_vec(&msg)?;
        let mut attempt = 0;
        loop {
            let mut headers = HeaderMap::new();
            headers.insert("Nats-Msg-Id", self.cfg.rig.identities_msg_id(f.frame).as_str());
            match publish_stored(&self.js, self.cfg.rig.identities_subject(), headers, body.clone()).await {
                Ok(()) => break,
                Err(e) => {
                    eprintln!("serve {}: publishing frame {}: {e}; retrying", self.cfg.rig, f.frame);
                    backoff(attempt).await;
                    attempt += 1;
                }
            }
        }
        self.answered += 1;
        self.answered_this_run += 1;
        if self.answered.is_multiple_of(self.cfg.checkpoint_every.max(1)) {
            self.checkpoint().await;
        }
        Ok(())
    }

    /// Sends a rejected message's headers and reason to the dead-letter
    /// subject (its id `<rig>/dead/<seq>`, so a replay after a restart adds no copy).
    async fn dead_letter(&self, subject: &str, headers: Option<&HeaderMap>, seq: u64, reason: &str) {
        eprintln!("serve {}: dead letter (sequence {seq}, {subject}): {reason}", self.cfg.rig);
        let mut h = headers.cloned().unwrap_or_default();
        h.insert("Nats-Msg-Id", format!("{}/dead/{seq}", self.cfg.rig).as_str());
        h.insert("Mvassoc-Reason", reason);
        h.insert("Mvassoc-Subject", subject);
        h.insert("Mvassoc-Sequence", seq.to_string().as_str());
        let body = serde_json::json!({"reason": reason, "subject": subject, "stream_sequence": seq}).to_string();
        for attempt in 0..20 {
            match publish_stored(&self.js, self.cfg.rig.dead_subject(), h.clone(), body.clone().into_bytes()).await {
                Ok(()) => return,
                Err(e) => {
                    eprintln!("serve {}: dead-lettering sequence {seq}: {e}; retrying", self.cfg.rig);
                    backoff(attempt).await;
                }
            }
        }
    }

    /// Writes the checkpoint (retrying until stored). With `fused`, the
    /// engine's fused state goes first to an object of its own, named by the
    /// frames answered and its content; the key-value entry naming it is the
    /// commit, and the object the previous checkpoint named is then deleted.
    async fn checkpoint(&mut self) {
        let mut fused_name = None;
        if let (Some(fr), Some(state)) = (&self.fused, self.engine.fused_state()) {
            let mut bytes = Vec::new();
            ciborium::into_writer(&state, &mut bytes).expect("the fused state serialises");
            let name = format!("state/{:012}-{}", self.answered, &mvassoc_pipeline::cache::hex(&Sha256::digest(&bytes))[..16]);
            if fr.last_state.as_deref() != Some(name.as_str()) {
                let what = format!("serve {}: writing the fused state {name} ({} bytes)", self.cfg.rig, bytes.len());
                let put = crate::worker::retrying(&what, || async {
                    let meta = object_store::ObjectMetadata { name: name.clone(), chunk_size: Some(crate::worker::UPLOAD_CHUNK), ..Default::default() };
                    fr.states.put(meta, &mut bytes.as_slice()).await.map(|_| ()).map_err(|e| anyhow::anyhow!("{e}"))
                });
                if let Err(e) = put.await {
                    // The previous checkpoint stays the one to restart from.
                    eprintln!("{e:#}; the checkpoint is left as it was");
                    return;
                }
            }
            fused_name = Some(name);
        }
        let c = Checkpoint {
            version: CHECKPOINT_VERSION,
            fingerprint: self.fingerprint.clone(),
            next_seq: self.next_seq,
            answered: self.answered,
            assembler: self.assembler.clone(),
            online: self.engine.state().clone(),
            queue: self.queue.iter().map(|q| q.frame.clone()).collect(),
            fused: fused_name.clone(),
        };
        let body = serde_json::to_vec(&c).expect("the state serialises");
        let mut attempt = 0;
        loop {
            match self.kv.put(CHECKPOINT_KEY, body.clone().into()).await {
                Ok(_) => {
                    if let Some(fr) = &mut self.fused {
                        if let Some(old) = fr.last_state.take().filter(|o| Some(o) != fused_name.as_ref()) {
                            if let Err(e) = fr.states.delete(&old).await {
                                eprintln!("serve {}: deleting the old fused state {old}: {e}", self.cfg.rig);
                            }
                        }
                        fr.last_state = fused_name;
                    }
                    return;
                }
                Err(e) => {
                    eprintln!("serve {}: writing the checkpoint ({} bytes): {e}; retrying", self.cfg.rig, body.len());
                    backoff(attempt).await;
                    attempt += 1;
                }
            }
        }
    }
}

/// Publishes to a stream and waits until the broker has stored it.
async fn publish_stored(js: &jetstream::Context, subject: String, headers: HeaderMap, body: Vec<u8>) -> Result<(), String> {
    match js.publish_with_headers(subject, headers, body.into()).await {
        Ok(ack) => ack.await.map(|_| ()).map_err(|e| e.to_string()),
        Err(e) => Err(e.to_string()),
    }
}

fn time_now_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as i64)
}

/// Resolves on SIGINT or SIGTERM.
async fn shutdown() {
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("SIGTERM handler");
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
    }
    #[cfg(not(unix))]
    let _ = tokio::signal::ctrl_c().await;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_of_another_format_or_rig_is_refused_with_what_to_do() {
        // Format 1 kept each track's colours as six RGB values: it is refused
        // by its version, not by a field that no longer parses.
        let old = br#"{"version":1,"fingerprint":"f","next_seq":1,"answered":0,"assembler":{},"online":{"tracker":{"tracks":[{"colours":{"0":[1,2,3,4,5,6]}}]}}}"#;
        let e = parse_checkpoint(old, "mvassoc_rig_state", "f").err().expect("refused").to_string();
        assert!(e.contains("checkpoint format 1, this one reads 2") && e.contains("--reset"), "{e}");
        let e = parse_checkpoint(b"{not json", "mvassoc_rig_state", "f").err().expect("refused").to_string();
        assert!(e.contains("mvassoc_rig_state cannot be read"), "{e}");
    }
}
