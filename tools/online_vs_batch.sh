#!/usr/bin/env bash
# The online association against batch (BENCHMARKS.md "Online against batch"):
# fresh synthetic scenes (SEEDS, 20 frames, 25 people), exact calibration and
# 0.25 deg / 5 cm, annotation boxes and the simulated full-body detector;
# `associate --method $METHOD` (geometric unless set; fused matches with XFeat
# at the rendered 640x360, cached in a temporary folder) batch and `--online`;
# prints pooled F1 and IDF1 per run as TSV. People: $BODIES (default human, as
# `synth`; BENCHMARKS.md's tables before 2026-12-22 were BODIES=mannequin).
#   [METHOD=fused] tools/online_vs_batch.sh [BIN] [SEEDS...]   (defaults: target/release/mvassoc, 21 22 23)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/release/mvassoc}
shift || true
seeds=${*:-21 22 23}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
printf 'seed\tcalibration\tboxes\tmode\tpooled_f1\tidf1\tid_switches\n'
"$bin" models fetch xfeat >/dev/null
for seed in $seeds; do
  for err in exact 0.25,5; do
    ds=$dir/s$seed-$err
    if [ "$err" = exact ]; then e=(); else e=(--calib-error "$err" --calib-seed "$seed"); fi
    "$bin" synth --bodies "${BODIES:-human}" --out "$ds" --frames 20 --people 25 --seed "$seed" --size 640x360 --detections --quiet "${e[@]}" >/dev/null
    for boxes in annotations detections_full_body; do
      if [ "$boxes" = annotations ]; then b=(); else b=(--boxes "$ds/$boxes"); fi
      for mode in batch online; do
        if [ "$mode" = online ]; then o=(--online); else o=(); fi
        out=$dir/out
        "$bin" associate --dataset "$ds" --method "${METHOD:-geometric}" --size 640x360 --cache-dir "$dir/cache" --mosaic none --out "$out" --json "${b[@]}" "${o[@]}" 2>/dev/null >"$dir/m.json"
        python3 - "$dir/m.json" "$seed" "$err" "$boxes" "$mode" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
print("\t".join(sys.argv[2:6] + ["%.2f" % (100 * m["multiview"]["pooled"]["f1"]), "%.2f" % (100 * m["idf1"]), str(m["id_switches"])]))
PY
      done
    done
  done
done
