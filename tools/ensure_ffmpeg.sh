#!/usr/bin/env bash
# Makes sure of FFmpeg for the video tests (crates/video/tests/,
# crates/cli/tests/live.rs `camera_*`, `synth --video`): Debian's ffmpeg
# (with libx264) where apt-get can install it; and of an RTSP server for
# `camera_reads_an_rtsp_stream`: Debian's rtsp-server-perl. Prints
# `export MVASSOC_FFMPEG=<path>` and `export MVASSOC_RTSP_SERVER=<path>`.
set -euo pipefail
if ! command -v ffmpeg >/dev/null 2>&1 || ! command -v ffprobe >/dev/null 2>&1; then
  { apt-get install -y -qq ffmpeg >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq ffmpeg >/dev/null 2>&1; }; } ||
    { echo "cannot install Debian's ffmpeg; install FFmpeg (with libx264) or set MVASSOC_FFMPEG to an ffmpeg binary with ffprobe beside it" >&2; exit 1; }
fi
encoders=$(ffmpeg -hide_banner -encoders 2>/dev/null)
grep -q libx264 <<<"$encoders" || { echo "$(command -v ffmpeg) has no libx264 encoder (synth --video needs it)" >&2; exit 1; }
echo "export MVASSOC_FFMPEG=$(command -v ffmpeg)"
if ! command -v rtsp-server-perl >/dev/null 2>&1; then
  { apt-get install -y -qq rtsp-server-perl >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq rtsp-server-perl >/dev/null 2>&1; }; } ||
    { echo "cannot install Debian's rtsp-server-perl; install it or set MVASSOC_RTSP_SERVER to an RTSP server taking the same flags" >&2; exit 1; }
fi
echo "export MVASSOC_RTSP_SERVER=$(command -v rtsp-server-perl)"
