#!/usr/bin/env bash
# Live-mode throughput (BENCHMARKS.md "Live mode"): one `serve` end to end
# through a real broker, geometric on annotation boxes, the fixture's 7 views
# replayed with new frame numbers (--repeat). Starts its own nats-server on a
# loopback port with JetStream in a temporary folder, publishes FRAMES frames
# once, then times `serve --reset --stop-after FRAMES` (which consumes them
# all from the stream's start) with farm-bench: frames/s = FRAMES / the
# median wall time (start-up and the broker's round trips included).
#   tools/live_bench.sh [BIN] [REPEAT]   (defaults: target/release/mvassoc, 25 = 1000 frames)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/release/mvassoc}
repeat=${2:-25}
frames=$((40 * repeat))
eval "$(bash tools/ensure_nats_server.sh)"
dir=$(mktemp -d)
trap 'kill $(cat "$dir/pid") 2>/dev/null || true; sleep 1; rm -rf "$dir"' EXIT
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
"$MVASSOC_NATS_SERVER" -a 127.0.0.1 -p "$port" -js -sd "$dir/js" >"$dir/server.log" 2>&1 & echo $! >"$dir/pid"
sleep 1
url=nats://127.0.0.1:$port
"$bin" replay --nats "$url" --rig bench --dataset fixtures/wildtrack-mini --repeat "$repeat"
# The yardstick: the same frames as a dataset on disk (the fixture's annotations
# numbered as replay numbers them) through `associate --online`, no broker.
mkdir -p "$dir/long/annotations_positions"
cp -rL fixtures/wildtrack-mini/calibrations "$dir/long/"
python3 - "$dir/long/annotations_positions" "$repeat" <<'PY'
import os, shutil, sys
src = "fixtures/wildtrack-mini/annotations_positions"
names = sorted(os.listdir(src))
span = max(int(n.split(".")[0]) for n in names) + 1
for k in range(int(sys.argv[2])):
    for n in names:
        shutil.copy(os.path.join(src, n), os.path.join(sys.argv[1], "%08d.json" % (int(n.split(".")[0]) + k * span)))
PY
farm-bench -n "${RUNS:-3}" --timeout 1800 --vs "$bin associate --dataset $dir/long --method geometric --online --mosaic none --out $dir/batch" \
  -- "$bin" serve --nats "$url" --rig bench --dataset fixtures/wildtrack-mini --reset --stop-after "$frames"
echo "frames per run: $frames"

# Latency at a live rate: serve running, the frames replayed at --fps 10;
# latency_ms of each identities message (from its last camera message to
# publication), percentiles by `mvassoc live-stats`.
lat_frames=$((40 * ${LAT_REPEAT:-5}))
"$bin" serve --nats "$url" --rig lat --dataset fixtures/wildtrack-mini --stop-after "$lat_frames" 2>"$dir/lat.log" &
serve_pid=$!
sleep 1
"$bin" replay --nats "$url" --rig lat --dataset fixtures/wildtrack-mini --repeat "${LAT_REPEAT:-5}" --fps 10
wait $serve_pid
echo "latency at 10 frames/s over $lat_frames frames:"
"$bin" live-stats --nats "$url" --rig lat --json

# Memory over a long stream: the fixture looped to MEM_FRAMES frames; peak
# resident memory of serve after 1,000 frames and after all of them.
mem_frames=${MEM_FRAMES:-10000}
"$bin" replay --nats "$url" --rig mem --dataset fixtures/wildtrack-mini --repeat $((mem_frames / 40))
for n in 1000 "$mem_frames"; do
  echo "serve over $n frames:"
  /usr/bin/time -f "peak RSS %M KB, wall %e s" "$bin" serve --nats "$url" --rig mem --dataset fixtures/wildtrack-mini --reset --stop-after "$n" 2>&1 | grep 'peak RSS'
done
