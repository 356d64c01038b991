//! `mvassoc worker` and its client (docs/METHOD.md §10.6): stateless workers
//! pulling matching jobs from a work-queue stream, and the batch command's
//! side that hands them the frames.
//!
//! - Jobs: stream `MVASSOC_JOBS` (work-queue retention) on `mvassoc.jobs.>`,
//!   one message per frame job on `mvassoc.jobs.match`, its message id the
//!   job's content hash (a job sent twice is stored once).
//! - Workers share the durable consumer `workers` (explicit acks): each job
//!   goes to one worker; a worker that dies before acknowledging has its job
//!   delivered to another after the consumer's ack wait.
//! - Images: object store `mvassoc_<rig>_images`, each file under
//!   `sha256/<hex>` of its bytes (uploaded once, checked on download).
//! - Results: object store `mvassoc_results`, under the job's hash; a
//!   worker announces each on `mvassoc.results.<hash>`. A result is a pure
//!   function of the job, so a job run twice stores the same bytes.

use crate::connect::{backoff, connect, Connection};
use anyhow::{Context, Result};
use async_nats::jetstream::{self, consumer, object_store, stream};
use async_nats::HeaderMap;
use futures::StreamExt;
use indicatif::ProgressBar;
use mvassoc_correspondence::{Correspondence, Matcher};
use mvassoc_pipeline::remote::{decode_result, encode_result, job_hash, run_frame_job, FrameJob, JobFiles, PairCache, RemoteMatcher};
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, HashMap};
use std::time::Duration;
use tokio::io::AsyncReadExt;

/// The jobs' stream.
pub const JOBS_STREAM: &str = "MVASSOC_JOBS";
/// The subject of frame matching jobs.
pub const MATCH_SUBJECT: &str = "mvassoc.jobs.match";
/// The results' object store.
pub const RESULTS_STORE: &str = "mvassoc_results";
/// Chunks of uploaded images: 512 KiB, under the 1 MiB a default server takes
/// per message (the client's default, 128 KiB, made uploads of 1080p PNGs the
/// slowest part of a run).
pub(crate) const UPLOAD_CHUNK: usize = 512 * 1024;
/// The workers' shared durable consumer.
pub const WORKERS_CONSUMER: &str = "workers";

pub(crate) async fn ensure_jobs(js: &jetstream::Context) -> Result<()> {
    js.get_or_create_stream(stream::Config {
        name: JOBS_STREAM.into(),
        subjects: vec!["mvassoc.jobs.>".into()],
        retention: stream::RetentionPolicy::WorkQueue,
        storage: stream::StorageType::File,
        duplicate_window: Duration::from_secs(120),
        ..Default::default()
    })
    .await
    .map_err(|e| anyhow::anyhow!("stream {JOBS_STREAM}: {e}"))?;
    Ok(())
}

/// The object store `bucket`, created where missing.
pub(crate) async fn store(js: &jetstream::Context, bucket: &str) -> Result<object_store::ObjectStore> {
    if let Ok(s) = js.get_object_store(bucket).await {
        return Ok(s);
    }
    js.create_object_store(object_store::Config { bucket: bucket.into(), storage: stream::StorageType::File, ..Default::default() })
        .await
        .map_err(|e| anyhow::anyhow!("object store {bucket}: {e}"))
}

pub(crate) async fn read_object(s: &object_store::ObjectStore, name: &str) -> Result<Option<Vec<u8>>> {
    let mut obj = match s.get(name).await {
        Ok(o) => o,
        Err(e) if e.kind() == object_store::GetErrorKind::NotFound => return Ok(None),
        Err(e) => anyhow::bail!("object {name}: {e}"),
    };
    let mut bytes = Vec::new();
    obj.read_to_end(&mut bytes).await.with_context(|| format!("object {name}"))?;
    Ok(Some(bytes))
}

/// Tries `f` again after a back-off while it fails, up to about two minutes
/// (a broker restarting), then gives its error.
pub(crate) async fn retrying<T, F, Fut>(what: &str, mut f: F) -> Result<T>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T>>,
{
    let mut attempt = 0;
    loop {
        match f().await {
            Ok(v) => return Ok(v),
            Err(e) if attempt < 60 => {
                eprintln!("{what}: {e:#}; retrying");
                backoff(attempt).await;
                attempt += 1;
            }
            Err(e) => return Err(e.context(what.to_string())),
        }
    }
}

/// What a worker runs with.
pub struct WorkerConfig {
    /// The broker.
    pub connection: Connection,
    /// How long a job may go unacknowledged before it is delivered to another
    /// worker (the consumer's ack wait, set by the first worker that creates it).
    pub ack_wait: Duration,
    /// Stop after this many jobs (for tests and benchmarks).
    pub stop_after: Option<u64>,
}

/// Runs jobs until stopped (SIGINT/SIGTERM) or `stop_after` jobs are done.
pub fn work(cfg: WorkerConfig, matcher: &dyn Matcher) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
    rt.block_on(run_worker(cfg, matcher))
}

async fn run_worker(cfg: WorkerConfig, matcher: &dyn Matcher) -> Result<()> {
    let client = connect(&cfg.connection).await?;
    let js = jetstream::new(client.clone());
    ensure_jobs(&js).await?;
    let results = store(&js, RESULTS_STORE).await?;
    let stream = js.get_stream(JOBS_STREAM).await.map_err(|e| anyhow::anyhow!("stream {JOBS_STREAM}: {e}"))?;
    let consumer: consumer::PullConsumer = stream
        .get_or_create_consumer(
            WORKERS_CONSUMER,
            consumer::pull::Config {
                durable_name: Some(WORKERS_CONSUMER.into()),
                filter_subject: MATCH_SUBJECT.into(),
                ack_policy: consumer::AckPolicy::Explicit,
                ack_wait: cfg.ack_wait,
                ..Default::default()
            },
        )
        .await
        .map_err(|e| anyhow::anyhow!("consumer {WORKERS_CONSUMER} on {JOBS_STREAM}: {e}"))?;
    eprintln!("worker: waiting for jobs on {MATCH_SUBJECT}");
    let mut done = 0u64;
    let mut attempt = 0;
    let mut stores: HashMap<String, object_store::ObjectStore> = HashMap::new();
    let mut pairs = PairCache::default();
    loop {
        if cfg.stop_after.is_some_and(|n| done >= n) {
            return Ok(());
        }
        let batch = consumer.fetch().max_messages(1).expires(Duration::from_secs(1)).messages().await;
        let mut batch = match batch {
            Ok(b) => b,
            Err(e) => {
                eprintln!("worker: fetching: {e}; retrying");
                backoff(attempt).await;
                attempt += 1;
                continue;
            }
        };
        while let Some(m) = batch.next().await {
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    eprintln!("worker: receiving: {e}");
                    break;
                }
            };
            attempt = 0;
            let hash = job_hash(&m.payload);
            eprintln!("worker: taking job {hash}");
            let t = std::time::Instant::now();
            let outcome = run_one(&js, &results, &mut stores, &mut pairs, &hash, &m.payload, matcher).await;
            match outcome {
                Ok(()) => {
                    client.publish(format!("mvassoc.results.{hash}"), bytes::Bytes::new()).await.ok();
                    // An acknowledgement lost to a broker restart only means the
                    // job comes back, and its stored result makes it quick.
                    if let Err(e) = m.double_ack().await {
                        eprintln!("worker: acknowledging job {hash}: {e}");
                    }
                    eprintln!("worker: done job {hash} in {:.3} s", t.elapsed().as_secs_f64());
                    done += 1;
                }
                Err(e) => {
                    // A job this worker cannot run (another matcher, a missing
                    // image) goes back for another worker, later.
                    eprintln!("worker: job {hash}: {e:#}");
                    m.ack_with(jetstream::AckKind::Nak(Some(Duration::from_secs(5)))).await.ok();
                }
            }
        }
    }
}

async fn run_one(
    js: &jetstream::Context,
    results: &object_store::ObjectStore,
    stores: &mut HashMap<String, object_store::ObjectStore>,
    pairs: &mut PairCache,
    hash: &str,
    payload: &[u8],
    matcher: &dyn Matcher,
) -> Result<()> {
    if results.info(hash).await.is_ok() {
        return Ok(()); // done before (a redelivery after the result was stored)
    }
    let job: FrameJob = serde_json::from_slice(payload).context("the job is not a frame job")?;
    if !stores.contains_key(&job.store) {
        stores.insert(job.store.clone(), store(js, &job.store).await?);
    }
    let images_store = &stores[&job.store];
    let mut images = BTreeMap::new();
    for v in &job.views {
        let bytes = read_object(images_store, &v.object).await?.with_context(|| format!("image {} is not in {}", v.object, job.store))?;
        anyhow::ensure!(mvassoc_pipeline::cache::hex(&Sha256::digest(&bytes)) == v.sha256, "image {}: its bytes do not have the job's sha256", v.object);
        let img = image::load_from_memory(&bytes).with_context(|| format!("image {}: cannot decode", v.object))?.to_rgb8();
        images.insert(v.camera, img);
    }
    // The matcher runs on this thread (its own rayon pool inside).
    let per_pair = run_frame_job(&job, &images, matcher, pairs)?;
    let bytes = encode_result(hash, &per_pair);
    results.put(hash, &mut bytes.as_slice()).await.map_err(|e| anyhow::anyhow!("storing result {hash}: {e}"))?;
    Ok(())
}

/// Sends a job to the workers (retrying through a broker restart) unless its
/// result is stored already; returns its hash and whether the result is there.
pub(crate) async fn send_job(js: &jetstream::Context, results: &object_store::ObjectStore, job: &FrameJob) -> Result<(String, bool)> {
    let bytes = job.to_bytes();
    let hash = job_hash(&bytes);
    if results.info(&hash).await.is_ok() {
        return Ok((hash, true));
    }
    retrying(&format!("sending job {hash}"), || async {
        let mut h = HeaderMap::new();
        h.insert("Nats-Msg-Id", hash.as_str());
        let ack = js.publish_with_headers(MATCH_SUBJECT, h, bytes.clone().into()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
        ack.await.map(|_| ()).map_err(|e| anyhow::anyhow!("{e}"))
    })
    .await?;
    Ok((hash, false))
}

/// A job's result when a worker has stored it (`None`: not yet, or the broker
/// cannot be read just now: look again); an unreadable result is an error.
pub(crate) async fn stored_result(results: &object_store::ObjectStore, hash: &str, pairs: usize) -> Result<Option<Vec<Vec<Correspondence>>>> {
    match read_object(results, hash).await {
        Ok(Some(bytes)) => decode_result(hash, &bytes, pairs).map(Some).map_err(anyhow::Error::msg),
        Ok(None) => Ok(None),
        Err(e) => {
            eprintln!("reading result {hash}: {e:#}; looking again");
            Ok(None)
        }
    }
}

/// The batch command's side: hands frame jobs to the workers through the
/// broker and waits for their results.
#[derive(Debug)]
pub struct NatsMatching {
    connection: Connection,
    images: String,
}

impl NatsMatching {
    /// Workers reached through `connection`; the images go to the object
    /// store `mvassoc_<rig>_images`.
    pub fn new(connection: Connection, rig: &crate::Rig) -> Self {
        Self { connection, images: rig.images_bucket() }
    }
}

impl RemoteMatcher for NatsMatching {
    fn store(&self) -> String {
        self.images.clone()
    }

    fn run(&self, jobs: Vec<JobFiles>, progress: &ProgressBar) -> Result<Vec<Vec<Vec<Correspondence>>>> {
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().context("starting the async runtime")?;
        rt.block_on(self.run_async(jobs, progress))
    }
}

impl NatsMatching {
    async fn run_async(&self, jobs: Vec<JobFiles>, progress: &ProgressBar) -> Result<Vec<Vec<Vec<Correspondence>>>> {
        let client = connect(&self.connection).await?;
        let js = jetstream::new(client.clone());
        ensure_jobs(&js).await?;
        let images = store(&js, &self.images).await?;
        let results = store(&js, RESULTS_STORE).await?;
        let mut notices = client.subscribe("mvassoc.results.>").await.map_err(|e| anyhow::anyhow!("subscribing to results: {e}"))?;
        let mut uploaded = std::collections::HashSet::new();
        let mut hashes = Vec::with_capacity(jobs.len());
        for jf in &jobs {
            for (object, path) in &jf.files {
                if uploaded.insert(object.clone()) && images.info(object).await.is_err() {
                    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read the image", path.display()))?;
                    retrying(&format!("uploading {}", path.display()), || async {
                        let meta = object_store::ObjectMetadata { name: object.clone(), chunk_size: Some(UPLOAD_CHUNK), ..Default::default() };
                        images.put(meta, &mut bytes.as_slice()).await.map(|_| ()).map_err(|e| anyhow::anyhow!("{e}"))
                    })
                    .await?;
                }
            }
            hashes.push(send_job(&js, &results, &jf.job).await?.0);
        }
        eprintln!("{} frame jobs sent to the workers ({MATCH_SUBJECT})", jobs.len());
        let mut out: Vec<Option<Vec<Vec<Correspondence>>>> = vec![None; jobs.len()];
        let mut left = jobs.len();
        let started = std::time::Instant::now();
        let mut last_word = started;
        loop {
            // Collect what is stored (every pass: a notice can be missed).
            for k in 0..jobs.len() {
                if out[k].is_some() {
                    continue;
                }
                if let Some(r) = stored_result(&results, &hashes[k], jobs[k].job.pairs.len()).await? {
                    progress.inc(r.len() as u64);
                    out[k] = Some(r);
                    left -= 1;
                }
            }
            if left == 0 {
                break;
            }
            if last_word.elapsed() > Duration::from_secs(30) {
                last_word = std::time::Instant::now();
                progress.println(format!(
                    "waiting for the workers: {} of {} frame jobs done after {:.0} s (is an `mvassoc worker --nats {}` running?)",
                    jobs.len() - left,
                    jobs.len(),
                    started.elapsed().as_secs_f64(),
                    self.connection.url
                ));
            }
            // Wait for a notice, or look again in 2 s.
            let _ = tokio::time::timeout(Duration::from_secs(2), notices.next()).await;
        }
        Ok(out.into_iter().map(|r| r.expect("every job has its result")).collect())
    }
}
