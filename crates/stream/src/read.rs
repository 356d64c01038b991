//! Reading a rig's identities and dead letters back (the tests', the demo's
//! and a dashboard's view of the output streams).

use crate::connect::{connect, Connection};
use crate::names::Rig;
use crate::schema::IdentitiesMessage;
use anyhow::{Context, Result};
use async_nats::jetstream::{self, consumer};
use futures::StreamExt;
use std::time::Duration;

/// One stored message: its stream sequence, headers as (name, value) and body.
pub type Stored = (u64, Vec<(String, String)>, Vec<u8>);

/// Every message of stream `name` now (an ephemeral ordered read from the start).
pub async fn read_stream(js: &jetstream::Context, name: &str) -> Result<Vec<Stored>> {
    let mut stream = js.get_stream(name).await.map_err(|e| anyhow::anyhow!("stream {name}: {e}"))?;
    let last = stream.info().await.map_err(|e| anyhow::anyhow!("stream {name}: {e}"))?.state.last_sequence;
    let mut out = Vec::new();
    if last == 0 {
        return Ok(out);
    }
    let c = stream
        .create_consumer(consumer::pull::Config { ack_policy: consumer::AckPolicy::None, ..Default::default() })
        .await
        .map_err(|e| anyhow::anyhow!("consumer on {name}: {e}"))?;
    'read: loop {
        let mut batch = c.fetch().max_messages(1000).expires(Duration::from_millis(200)).messages().await.map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        let mut got = 0;
        while let Some(m) = batch.next().await {
            let m = m.map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
            let seq = m.info().map_err(|e| anyhow::anyhow!("{name}: {e}"))?.stream_sequence;
            let headers = m
                .headers
                .iter()
                .flat_map(|h| h.iter().flat_map(|(k, vs)| vs.iter().map(move |v| (k.to_string(), v.to_string()))))
                .collect();
            out.push((seq, headers, m.payload.to_vec()));
            got += 1;
            if seq >= last {
                break 'read;
            }
        }
        if got == 0 {
            break;
        }
    }
    Ok(out)
}

/// Every message of stream `name`, each read as JSON of type `T`.
fn read_json<T: serde::de::DeserializeOwned>(connection: &Connection, name: &str, what: &str) -> Result<Vec<T>> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async {
        let js = jetstream::new(connect(connection).await?);
        read_stream(&js, name)
            .await?
            .into_iter()
            .map(|(seq, _, body)| serde_json::from_slice(&body).with_context(|| format!("{what} {seq}")))
            .collect()
    })
}

/// The rig's identities messages, in stream order.
pub fn identities(connection: &Connection, rig: &Rig) -> Result<Vec<IdentitiesMessage>> {
    read_json(connection, &rig.identities_stream(), "identities message")
}

/// The rig's dead letters: (the `Mvassoc-Reason` header, the original subject).
pub fn dead_letters(connection: &Connection, rig: &Rig) -> Result<Vec<(String, String)>> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async {
        let js = jetstream::new(connect(connection).await?);
        let header = |h: &[(String, String)], k: &str| h.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone()).unwrap_or_default();
        Ok(read_stream(&js, &rig.dead_stream())
            .await?
            .into_iter()
            .map(|(_, h, _)| (header(&h, "Mvassoc-Reason"), header(&h, "Mvassoc-Subject")))
            .collect())
    })
}

/// An object of an object store (`None`: there is no such object).
pub fn object(connection: &Connection, bucket: &str, name: &str) -> Result<Option<Vec<u8>>> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async {
        let js = jetstream::new(connect(connection).await?);
        let store = js.get_object_store(bucket).await.map_err(|e| anyhow::anyhow!("object store {bucket}: {e}"))?;
        crate::worker::read_object(&store, name).await
    })
}

/// The names of the objects in an object store (deleted ones left out).
pub fn object_names(connection: &Connection, bucket: &str) -> Result<Vec<String>> {
    use futures::StreamExt;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async {
        let js = jetstream::new(connect(connection).await?);
        let store = js.get_object_store(bucket).await.map_err(|e| anyhow::anyhow!("object store {bucket}: {e}"))?;
        let mut list = store.list().await.map_err(|e| anyhow::anyhow!("listing {bucket}: {e}"))?;
        let mut names = Vec::new();
        while let Some(o) = list.next().await {
            let o = o.map_err(|e| anyhow::anyhow!("listing {bucket}: {e}"))?;
            if !o.deleted {
                names.push(o.name);
            }
        }
        Ok(names)
    })
}

/// The frame messages of a rig's stream, in storage order.
pub fn frames(connection: &Connection, rig: &Rig) -> Result<Vec<crate::schema::FrameMessage>> {
    read_json(connection, &rig.frames_stream(), "frame message")
}
