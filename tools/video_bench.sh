#!/usr/bin/env bash
# Video benchmarks (BENCHMARKS.md "Video in"): run after
# `cargo build --release -p mvassoc`.
#
# 1. ingest: `mvassoc ingest --fps 2` of a 1080p H.264 recording (30 s at 25
#    frames/s, made here from OpenCV's vtest.avi scaled up) against FFmpeg's
#    own extraction of the same frames to PNG (`ffmpeg -vf fps=2 %08d.png`),
#    alternating A B A B ..., each run's wall time and the median ratio; the
#    real-time factor is the recording's 30 s over ingest's median.
# 2. camera: `mvassoc camera --detect centernet` playing the same recording
#    in real time at 2 frames/s against a nats-server of its own, with
#    --tiles auto and none: frames published and dropped, detection time;
#    and unpaced at 10 frames/s, its CPU seconds per frame (the cost of a
#    camera at 10 frames/s, in cores).
#
# Env: MVASSOC_BENCH_DIR (default target/video-bench), RUNS (default 5),
# MVASSOC_OPENCV_DATA (vtest.avi's folder), MVASSOC_NATS_SERVER.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/mvassoc
[ -x "$bin" ] || { echo "build first: cargo build --release -p mvassoc" >&2; exit 1; }
dir=${MVASSOC_BENCH_DIR:-target/video-bench}
runs=${RUNS:-5}
data=${MVASSOC_OPENCV_DATA:-/usr/share/doc/opencv-doc/examples/data}
mkdir -p "$dir"
video="$dir/vtest_1080p25.mp4"
if [ ! -f "$video" ]; then
  ffmpeg -hide_banner -loglevel error -y -i "$data/vtest.avi" -t 30 -vf "scale=1920:1080,fps=25" \
    -c:v libx264 -preset medium -crf 23 -pix_fmt yuv420p "$video"
fi
cat > "$dir/rig.json" <<'JSON'
{"unit": "cm", "cameras": [{"name": "C1", "image_size": [1920, 1080], "K": [[1700, 0, 960], [0, 1700, 540], [0, 0, 1]],
 "distortion": [0, 0, 0, 0, 0], "rvec": [1.9, 0, 0], "t": [0, 0, 800]}]}
JSON
now() { date +%s.%N; }
median() { sort -g | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}'; }
: > "$dir/ingest.tsv"
for r in $(seq "$runs"); do
  rm -rf "$dir/ds" "$dir/ref"; mkdir -p "$dir/ref"
  t0=$(now); "$bin" ingest --video "C1=$video" --calibration "$dir/rig.json" --fps 2 --out "$dir/ds" >/dev/null 2>&1; t1=$(now)
  ffmpeg -hide_banner -loglevel error -i "$video" -vf fps=2 -start_number 0 "$dir/ref/%08d.png"; t2=$(now)
  echo "$(echo "$t1 - $t0" | bc) $(echo "$t2 - $t1" | bc)" >> "$dir/ingest.tsv"
done
n_ours=$(ls "$dir/ds/Image_subsets/C1" | wc -l); n_ref=$(ls "$dir/ref" | wc -l)
a=$(cut -d' ' -f1 "$dir/ingest.tsv" | median); b=$(cut -d' ' -f2 "$dir/ingest.tsv" | median)
ratio=$(awk '{print $1/$2}' "$dir/ingest.tsv" | median)
echo "ingest 1080p25 H.264, 30 s -> $n_ours frames at 2/s (ffmpeg: $n_ref): mvassoc ingest median ${a} s, ffmpeg to PNG ${b} s, ratio ${ratio} (median of $runs pairs); real time x$(echo "scale=2; 30 / $a" | bc)"

# The camera, against a nats-server of its own.
nats=${MVASSOC_NATS_SERVER:-nats-server}
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
rm -rf "$dir/js"
"$nats" -js -a 127.0.0.1 -p "$port" -sd "$dir/js" >/dev/null 2>&1 &
npid=$!
trap 'kill $npid 2>/dev/null || true' EXIT
sleep 1
for tiles in none auto; do
  log="$dir/camera_$tiles.log"
  /usr/bin/time -f "%e s wall, %U s user, %S s sys, %M KB" "$bin" camera --source "$video" --rig bench$tiles --camera 1 \
    --nats "nats://127.0.0.1:$port" --detect centernet --tiles "$tiles" --fps 2 --max-frames 40 > /dev/null 2> "$log" || true
  echo "camera 1080p at 2 frames/s in real time, --tiles $tiles: $(grep 'published' "$log" | tail -n 1 | sed 's/^camera C1: //'); $(tail -n 1 "$log")"
done
log="$dir/camera_10fps.log"
/usr/bin/time -f "%e %U %S" "$bin" camera --source "$video" --rig bench10 --camera 1 --nats "nats://127.0.0.1:$port" \
  --detect centernet --tiles none --fps 10 --no-pacing --max-frames 100 > /dev/null 2> "$log"
read -r wall user sys < <(tail -n 1 "$log")
echo "camera 1080p unpaced at 10 frames/s, --tiles none, 100 frames: $(grep 'published' "$log" | tail -n 1 | sed 's/^camera C1: //'); ${wall} s wall, $(echo "scale=3; ($user + $sys) / 100" | bc) CPU s per frame: $(echo "scale=2; ($user + $sys) / 10" | bc) cores per camera at 10 frames/s"
