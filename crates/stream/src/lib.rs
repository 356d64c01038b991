//! mvassoc live and distributed (docs/METHOD.md §10): the rig's cameras
//! publish frame messages to NATS JetStream, `serve` associates them frame by
//! frame with the online engine of `mvassoc-pipeline` and publishes one
//! identities message per frame, with its state checkpointed in the rig's
//! key-value bucket; `replay` publishes a dataset as a rig would.
//!
//! Only this crate has an async runtime (tokio); the association, the tracker
//! and the refinement stay synchronous libraries the service drives.
//! Subjects, messages and guarantees: docs/METHOD.md §10.

#![warn(missing_docs)]

pub mod assemble;
pub mod camera;
pub mod connect;
pub mod local;
pub mod names;
pub mod read;
pub mod replay;
pub mod schema;
pub mod serve;
pub mod worker;

pub use connect::Connection;
pub use names::Rig;
