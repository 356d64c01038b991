#!/usr/bin/env bash
# Matching workers (BENCHMARKS.md "Matching workers"): `associate --method fused
# --nats` on a rendered scene (FRAMES frames, 25 people, 1920x1080, matched at
# 1280x720 with XFeat) with 1 and with 2 single-threaded `mvassoc worker`
# processes, each run on a fresh nats-server (results are kept by job hash and
# would otherwise be reused), beside the same command matching locally on one
# thread. Prints wall times and the per-job cost the workers log.
#   tools/workers_bench.sh [BIN] [FRAMES]   (defaults: target/release/mvassoc, 6)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/release/mvassoc}
frames=${2:-6}
eval "$(bash tools/ensure_nats_server.sh)"
dir=$(mktemp -d)
trap 'pkill -P $$ 2>/dev/null || true; sleep 1; rm -rf "$dir"' EXIT
"$bin" synth --out "$dir/scene" --frames "$frames" --people 25 --quiet
"$bin" models fetch xfeat >/dev/null
run() { # $1 = number of workers (0: local)
  local n=$1 port url t0 t1
  port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  "$MVASSOC_NATS_SERVER" -a 127.0.0.1 -p "$port" -js -sd "$dir/js$n.$RANDOM" >/dev/null 2>&1 &
  local server=$!
  sleep 1
  url=nats://127.0.0.1:$port
  local pids=()
  for k in $(seq 1 "$n"); do
    "$bin" worker --nats "$url" --threads 1 2>"$dir/worker$n.$k.log" & pids+=($!)
  done
  sleep 2
  t0=$(date +%s.%N)
  if [ "$n" = 0 ]; then
    RAYON_NUM_THREADS=1 "$bin" associate --dataset "$dir/scene" --method fused --size 1280x720 --no-cache --mosaic none --out "$dir/out$n" >/dev/null 2>&1
  else
    "$bin" associate --dataset "$dir/scene" --method fused --size 1280x720 --no-cache --mosaic none --nats "$url" --out "$dir/out$n" >/dev/null 2>&1
  fi
  t1=$(date +%s.%N)
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  kill $server 2>/dev/null || true
  echo "workers=$n frames=$frames wall_s=$(python3 -c "print(round($t1 - $t0, 2))")"
}
for round in 1 2; do
  run 0; run 1; run 2
done
cmp "$dir/out0/identities.json" "$dir/out1/identities.json" && cmp "$dir/out0/identities.json" "$dir/out2/identities.json" && echo "identities: local = 1 worker = 2 workers"
