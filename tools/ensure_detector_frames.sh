#!/usr/bin/env bash
# Makes sure of the real pedestrian frames the CenterNet parity test reads
# (crates/detect/tests/centernet_parity.rs; fixtures/detector/centernet_*.json
# were computed by TF.js on exactly these pixels): Debian's opencv-doc
# (examples/data/vtest.avi, basketball1.png), and frames 0, 100, 200 and 300
# of vtest.avi decoded by the pinned opencv-python-headless in a venv of its
# own under target/ (vtest.avi is MPEG-4 part 2, which no Rust crate here
# decodes). Prints `export MVASSOC_DETECTOR_FRAMES=<folder>`.
set -euo pipefail
cd "$(dirname "$0")/.."
data=${MVASSOC_OPENCV_DATA:-/usr/share/doc/opencv-doc/examples/data}
if [ ! -f "$data/vtest.avi" ]; then
  { apt-get install -y -qq opencv-doc >/dev/null 2>&1 || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq opencv-doc >/dev/null 2>&1; }; } ||
    { echo "cannot install Debian's opencv-doc (vtest.avi); set MVASSOC_OPENCV_DATA to a folder holding vtest.avi and basketball1.png" >&2; exit 1; }
fi
out="target/detector-frames"
if [ ! -f "$out/vtest_300.png" ] || [ ! -f "$out/basketball1.png" ]; then
  venv="target/opencv-venv"
  [ -x "$venv/bin/python" ] || python3 -m venv "$venv" >&2
  "$venv/bin/python" -m pip install -q --disable-pip-version-check opencv-python-headless==5.1.0.95 numpy==2.4.6 >&2
  "$venv/bin/python" tools/detector/extract_frames.py "$data/vtest.avi" "$out" 0 100 200 300 >&2
  cp "$data/basketball1.png" "$out/"
fi
echo "export MVASSOC_DETECTOR_FRAMES=$PWD/$out"
