#!/usr/bin/env bash
# `serve --method fused` through the broker (BENCHMARKS.md "Live fused"): a
# rendered scene (FRAMES frames, 25 people, 1920x1080) replayed with its images,
# then `serve --method fused --size 1280x720` (XFeat) answering every frame
# with 1 and with 2 single-threaded `mvassoc worker` processes, each run on a
# fresh nats-server; the wall time of `serve` from its start to its last
# answer (`--stop-after FRAMES`), and the answers checked against
# `associate --online --method fused`.
#   tools/serve_fused_bench.sh [BIN] [FRAMES]   (defaults: target/release/mvassoc, 12)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/release/mvassoc}
frames=${2:-12}
eval "$(bash tools/ensure_nats_server.sh)"
dir=$(mktemp -d)
trap 'pkill -P $$ 2>/dev/null || true; sleep 1; rm -rf "$dir"' EXIT
"$bin" synth --out "$dir/scene" --frames "$frames" --people 25 --quiet
"$bin" models fetch xfeat >/dev/null
"$bin" associate --dataset "$dir/scene" --method fused --online --size 1280x720 --no-cache --mosaic none --out "$dir/batch" >/dev/null 2>&1
run() { # $1 = number of workers
  local n=$1 port url t0 t1
  port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  "$MVASSOC_NATS_SERVER" -a 127.0.0.1 -p "$port" -js -sd "$dir/js$n.$RANDOM" >/dev/null 2>&1 &
  local server=$!
  sleep 1
  url=nats://127.0.0.1:$port
  "$bin" replay --nats "$url" --rig bench --dataset "$dir/scene" --images >/dev/null 2>&1
  local pids=()
  for k in $(seq 1 "$n"); do
    "$bin" worker --nats "$url" --threads 1 2>"$dir/worker$n.$k.log" & pids+=($!)
  done
  sleep 2
  t0=$(date +%s.%N)
  "$bin" serve --nats "$url" --rig bench --dataset "$dir/scene" --method fused --size 1280x720 --stop-after "$frames" >/dev/null 2>"$dir/serve$n.log"
  t1=$(date +%s.%N)
  mkdir -p "$dir/live$n"
  "$bin" live-stats --nats "$url" --rig bench --json --identities "$dir/live$n/identities.json" > "$dir/stats$n.json"
  python3 - "$dir/batch/identities.json" "$dir/live$n/identities.json" "$n" "$t0" "$t1" "$frames" "$dir/stats$n.json" <<'PY'
import json, sys
batch, live, n, t0, t1, frames, stats = sys.argv[1:]
s = json.load(open(stats))
b, l = json.load(open(batch))["frames"], json.load(open(live))["frames"]
same = len(b) == len(l) and all(x == y for x, y in zip(b, l))
wall = float(t1) - float(t0)
print(f"workers={n} frames={frames} serve_wall_s={wall:.2f} frames_per_s={int(frames)/wall:.3f} "
      f"latency_ms_p50={s['latency_ms']['p50']:.0f} p99={s['latency_ms']['p99']:.0f} live_equals_batch={same}")
PY
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  kill $server 2>/dev/null || true
}
for round in 1 2; do
  run 1; run 2
done
