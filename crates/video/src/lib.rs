//! Video in and out for mvassoc (docs/METHOD.md §12): a rig's recordings
//! and live streams decoded at the rig's frame rate, each frame with its
//! source time, the cameras aligned on one clock; and frames encoded into
//! H.264 for the embedded scene's videos.
//!
//! Decoding and encoding are FFmpeg's, driven as a child process through
//! `ffmpeg-sidecar` (no codec in mvassoc, nothing to link; any FFmpeg build
//! a user has works, and what it decodes we decode). FFmpeg itself chooses
//! the frame nearest to each tick, so frames between ticks are decoded but
//! never converted to RGB or copied.

#![warn(missing_docs)]

pub mod counter;
pub mod decode;
pub mod encode;
pub mod ffmpeg;
pub mod ingest;
pub mod sync;

pub use decode::{decode, DecodeOptions, Decoder, Frame, Ticks};
pub use encode::{encode, EncodeOptions};
pub use ffmpeg::{probe, Ffmpeg, Probe};
pub use ingest::{ingest, IngestReport, IngestSpec};
pub use sync::{timeline, Sync, Timeline};
