#!/usr/bin/env bash
# IDF1 with annotation and detector boxes over fresh scenes (BENCHMARKS.md
# "Single-view claims"): renders each seed (20 frames, 25 people, 1280x720,
# the simulated detector's boxes) once into $MVASSOC_TRACK_DIR, then runs
# `associate --method geometric` with the annotations, the full-body and the
# visible-part detections, and prints one line per run.
#
#   tools/tracking_bench.sh [MVASSOC_BIN] [extra associate args, e.g. --online]
#
# Seeds: $SEEDS (default "3 4 5 6 7 8 11 12 13"). People: $BODIES (default
# human, as `synth`; the tables of BENCHMARKS.md before 2026-12-22 14:00 UTC
# were made with BODIES=mannequin).
set -euo pipefail
BIN=${1:-target/release/mvassoc}
shift || true
DIR=${MVASSOC_TRACK_DIR:-target/tracking-bench}
TAG=${MVASSOC_TRACK_TAG:-run}
mkdir -p "$DIR"
printf 'seed\tboxes\tIDF1 %%\tdetector F1 %% (bound)\tID switches\tassociation F1 %%\n'
for s in ${SEEDS:-3 4 5 6 7 8 11 12 13}; do
  ds="$DIR/${BODIES:-human}-s$s"
  [ -d "$ds/annotations_positions" ] || "$BIN" synth --bodies "${BODIES:-human}" --out "$ds" --frames 20 --people 25 --seed "$s" --size 1280x720 --detections --quiet
  for kind in annotations detections_full_body detections; do
    out="$DIR/out/$TAG/${BODIES:-human}-s$s-$kind"
    mkdir -p "$out"
    boxes=()
    [ "$kind" = annotations ] || boxes=(--boxes "$ds/$kind")
    "$BIN" associate --dataset "$ds" --method geometric "${boxes[@]}" --mosaic none --out "$out" "$@" >/dev/null 2>"$out/stderr"
    python3 - "$out/metrics.json" "$s" "$kind" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
d = m.get("detector_pooled") or {"f1": 1.0}
print(f"{sys.argv[2]}\t{sys.argv[3]}\t{100 * m['idf1']:.2f}\t{100 * d['f1']:.2f}\t{m['id_switches']}\t{100 * m['multiview']['pooled']['f1']:.2f}")
PY
  done
done
