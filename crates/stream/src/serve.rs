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
use async_nats::jetstream::{self, consumer};
use async_nats::HeaderMap;
use futures::StreamExt;
use mvassoc_datasets::CameraIndex;
use mvassoc_geometry::{Camera, ImageSize};
use mvassoc_pipeline::online::{OnlineAssociator, OnlineOptions, OnlineState};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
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
}

/// The checkpoint's schema version.
const CHECKPOINT_VERSION: u32 = 1;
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
}

/// A digest of everything the answers depend on besides the messages.
fn fingerprint(cfg: &ServeConfig) -> String {
    let mut h = Sha256::new();
    for c in &cfg.cameras {
        h.update(format!("{:?}|{:?}|{:?}|{:?}|{:?};", c.k, c.r, c.t, c.size, c.distortion).as_bytes());
    }
    h.update(format!("{:?}|{:?}|{}", cfg.pairs, cfg.online, cfg.max_wait_ms).as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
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
}

/// Runs the service until it is stopped (SIGINT/SIGTERM: a checkpoint, then
/// exit) or `stop_after` frames are answered.
pub fn serve(cfg: ServeConfig) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().context("starting the async runtime")?;
    rt.block_on(run(cfg))
}

async fn run(cfg: ServeConfig) -> Result<()> {
    let client = connect(&cfg.connection).await?;
    let js = jetstream::new(client);
    ensure_rig(&js, &cfg.rig).await?;
    let kv = js.get_key_value(cfg.rig.state_bucket()).await.map_err(|e| anyhow::anyhow!("bucket {}: {e}", cfg.rig.state_bucket()))?;
    let mut engine = OnlineAssociator::new(cfg.cameras.clone(), &cfg.pairs, cfg.online)?;
    let mut assembler = Assembler::new(cfg.cameras.len(), cfg.max_wait_ms);
    let fp = fingerprint(&cfg);
    let (mut next_seq, mut answered) = (1, 0);
    let stored = kv.get(CHECKPOINT_KEY).await.map_err(|e| anyhow::anyhow!("reading the checkpoint from {}: {e}", cfg.rig.state_bucket()))?;
    match stored {
        Some(bytes) if !cfg.reset => {
            let c: Checkpoint = serde_json::from_slice(&bytes)
                .map_err(|e| anyhow::anyhow!("the checkpoint in {} cannot be read ({e}); start with --reset to discard it", cfg.rig.state_bucket()))?;
            anyhow::ensure!(
                c.version == CHECKPOINT_VERSION && c.fingerprint == fp,
                "the checkpoint in {} was written with another calibration, camera pairs or options; start with --reset to discard it",
                cfg.rig.state_bucket()
            );
            engine.restore(c.online)?;
            assembler = c.assembler;
            (next_seq, answered) = (c.next_seq, c.answered);
            eprintln!("serve {}: continuing after {answered} frames from stream sequence {next_seq}", cfg.rig);
        }
        _ => eprintln!("serve {}: starting afresh", cfg.rig),
    }
    let sizes = cfg.cameras.iter().map(|c| c.size).collect();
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
    };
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
                let batch = tokio::select! {
                    b = consumer.fetch().max_messages(512).expires(Duration::from_millis(50)).messages() => b,
                    _ = &mut stop => { self.checkpoint().await; eprintln!("serve {}: stopped after {} frames", self.cfg.rig, self.answered); return Ok(()); }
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
                if got == 0 {
                    // Caught up: the clock closes frames whose wait has passed.
                    let now = (time_now_ms()) - CLOCK_GRACE_MS;
                    let closed = self.assembler.tick(now);
                    if !closed.is_empty() {
                        for f in closed {
                            self.answer(f).await?;
                        }
                        // A decision of the clock is not in the messages: keep it.
                        self.checkpoint().await;
                        if self.done() {
                            return Ok(());
                        }
                    }
                }
            }
        }
    }

    fn done(&self) -> bool {
        self.cfg.stop_after.is_some_and(|n| self.answered_this_run >= n)
    }

    /// One message from the frame stream.
    async fn take(&mut self, subject: &str, headers: Option<&HeaderMap>, payload: &[u8], seq: u64, ms: i64) -> Result<()> {
        let parsed = parse_frame(&self.cfg.rig, &self.sizes, subject, payload);
        let offered = match parsed {
            Ok(f) => {
                let frame = f.frame;
                let r = self.assembler.offer(f, ms);
                if r.is_ok() {
                    self.arrival.insert(frame, Instant::now());
                }
                r
            }
            Err(e) => Err(e),
        };
        match offered {
            Ok(closed) => {
                for f in closed {
                    self.answer(f).await?;
                    if self.answered.is_multiple_of(self.cfg.checkpoint_every.max(1)) {
                        self.checkpoint().await;
                    }
                }
            }
            Err(reason) => self.dead_letter(subject, headers, seq, &reason).await,
        }
        Ok(())
    }

    /// Associates a frame and publishes its identities (retrying until stored).
    async fn answer(&mut self, f: Assembled) -> Result<()> {
        let out = self.engine.step(f.frame, &f.boxes())?;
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

    /// Writes the checkpoint (retrying until stored).
    async fn checkpoint(&self) {
        let c = Checkpoint {
            version: CHECKPOINT_VERSION,
            fingerprint: self.fingerprint.clone(),
            next_seq: self.next_seq,
            answered: self.answered,
            assembler: self.assembler.clone(),
            online: self.engine.state().clone(),
        };
        let body = serde_json::to_vec(&c).expect("the state serialises");
        let mut attempt = 0;
        loop {
            match self.kv.put(CHECKPOINT_KEY, body.clone().into()).await {
                Ok(_) => return,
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
