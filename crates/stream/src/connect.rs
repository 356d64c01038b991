//! How every mvassoc process reaches the broker: one set of options
//! (`--nats URL`, credentials, a CA for TLS), one connect with a one-line
//! error, and the streams and buckets of a rig created where missing.

use crate::names::Rig;
use anyhow::{Context, Result};
use async_nats::jetstream::{self, stream};
use std::path::PathBuf;
use std::time::Duration;

/// Where the broker is and who we are to it.
#[derive(Clone, Debug, Default)]
pub struct Connection {
    /// `nats://host:port` (several comma-separated for a cluster).
    pub url: String,
    /// A NATS credentials file (JWT + NKey seed; decentralised auth).
    pub creds: Option<PathBuf>,
    /// User and password (server-configured users).
    pub user: Option<String>,
    /// The user's password.
    pub password: Option<String>,
    /// A PEM file of CAs to verify the server's TLS certificate with.
    pub tls_ca: Option<PathBuf>,
    /// The client's name as the server lists it (`serve plaza`, ...).
    pub name: String,
}

/// How long a first connect may take before it fails.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// Connects; after that the client reconnects by itself for as long as the
/// process runs (what is sent meanwhile is retried by the callers).
pub async fn connect(c: &Connection) -> Result<async_nats::Client> {
    let mut o = async_nats::ConnectOptions::new().name(&c.name).connection_timeout(CONNECT_TIMEOUT).max_reconnects(None);
    if let Some(p) = &c.creds {
        o = o.credentials_file(p).await.with_context(|| format!("{}: --creds file cannot be read", p.display()))?;
    }
    match (&c.user, &c.password) {
        (Some(u), Some(p)) => o = o.user_and_password(u.clone(), p.clone()),
        (None, None) => {}
        _ => anyhow::bail!("--user and --password go together"),
    }
    if let Some(ca) = &c.tls_ca {
        anyhow::ensure!(ca.is_file(), "{}: --tls-ca file not found", ca.display());
        o = o.add_root_certificates(ca.clone()).require_tls(true);
    }
    o.connect(c.url.as_str()).await.map_err(|e| anyhow::anyhow!("--nats {}: cannot connect: {e}", c.url))
}

/// How long the identities stream remembers message ids: a restarted
/// associator that answers frames again within this window is deduplicated.
pub const DEDUP_WINDOW: Duration = Duration::from_secs(3600);

/// Creates the rig's frame stream where missing: all a camera needs (with
/// the least privilege of docs/DEPLOY.md it may only look it up).
pub async fn ensure_frames(js: &jetstream::Context, rig: &Rig) -> Result<()> {
    ensure_streams(js, &[(rig.frames_stream(), rig.frames_wildcard(), Duration::from_secs(120))]).await
}

async fn ensure_streams(js: &jetstream::Context, streams: &[(String, String, Duration)]) -> Result<()> {
    for (name, subject, window) in streams.iter().cloned() {
        js.get_or_create_stream(stream::Config {
            name: name.clone(),
            subjects: vec![subject],
            storage: stream::StorageType::File,
            duplicate_window: window,
            // A day of a rig's history; a deployment sets its own limits.
            max_age: Duration::from_secs(24 * 3600),
            ..Default::default()
        })
        .await
        .map_err(|e| anyhow::anyhow!("stream {name}: {e}"))?;
    }
    Ok(())
}

/// Creates the rig's streams and state bucket where missing (idempotent).
pub async fn ensure_rig(js: &jetstream::Context, rig: &Rig) -> Result<()> {
    ensure_streams(
        js,
        &[
            (rig.frames_stream(), rig.frames_wildcard(), Duration::from_secs(120)),
            (rig.identities_stream(), rig.identities_subject(), DEDUP_WINDOW),
            (rig.dead_stream(), rig.dead_subject(), Duration::from_secs(120)),
        ],
    )
    .await?;
    // The bucket's stream, made as the client's `create_key_value` makes it
    // (async-nats 0.53, `kv_to_stream_config`) but without its account query,
    // whose reply from nats-server 2.9 (Debian's) that client cannot read.
    let bucket = rig.state_bucket();
    js.get_or_create_stream(stream::Config {
        name: format!("KV_{bucket}"),
        subjects: vec![format!("$KV.{bucket}.>")],
        max_messages_per_subject: 1,
        storage: stream::StorageType::File,
        allow_rollup: true,
        deny_delete: true,
        allow_direct: true,
        discard: stream::DiscardPolicy::New,
        num_replicas: 1,
        ..Default::default()
    })
    .await
    .map_err(|e| anyhow::anyhow!("key-value bucket {bucket}: {e}"))?;
    Ok(())
}

/// Waits before the `attempt`-th retry (0-based): 50 ms doubling to 2 s.
pub async fn backoff(attempt: u32) {
    tokio::time::sleep(Duration::from_millis((50u64 << attempt.min(6)).min(2000))).await;
}
