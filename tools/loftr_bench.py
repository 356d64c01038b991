#!/usr/bin/env python3
"""Time kornia's LoFTR on CPU (2 threads, random weights, full outdoor config) for the benchmark
in BENCHMARKS.md ("## LoFTR"); the Rust side is crates/matchers/benches/loftr.rs on the same
inputs. Run each configuration in its own process under /usr/bin/time -v for peak memory.

  python3 tools/loftr_bench.py --prepare            # writes the inputs under target/loftr-bench/
  python3 tools/loftr_bench.py --size 1280x720 --mode full --runs 2
  python3 tools/loftr_bench.py --size 1280x720 --mode masked --runs 2

python3 of a virtual environment with torch, kornia 0.9.x, opencv-python and scikit-image.
--dir DIR (default $MVASSOC_LOFTR_BENCH_DIR, else target/loftr-bench) is the folder of the
inputs and results; the Rust bench reads the same variable (or its own --dir).

Inputs: the astronaut photo and a homography-warped copy (tools/loftr_fixtures.py), plus for
the association setting a WILDTRACK-like synthetic frame description: overlap masks of a
strong plane homography and 20 person-sized boxes in view a (boxes.json).
"""
import argparse
import json
import os
import sys
import time

import cv2
import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import loftr_fixtures as lf  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The inputs' folder: --dir, else $MVASSOC_LOFTR_BENCH_DIR, else target/loftr-bench.
OUT = os.environ.get("MVASSOC_LOFTR_BENCH_DIR") or os.path.join(REPO, "target", "loftr-bench")


def prepare():
    os.makedirs(OUT, exist_ok=True)
    rng = np.random.default_rng(7)
    for w, h in ((640, 480), (1280, 720)):
        a, b, _ = lf.make_pair(w, h)
        cv2.imwrite(f"{OUT}/a_{w}x{h}.png", a)
        cv2.imwrite(f"{OUT}/b_{w}x{h}.png", b)
        # overlap of two oblique views of the ground: a strong homography
        src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
        dst = np.float32([[0.55 * w, 0.25 * h], [1.6 * w, 0.0 * h], [1.2 * w, 1.5 * h], [-0.05 * w, 1.0 * h]])
        hm = cv2.getPerspectiveTransform(src, dst).astype(np.float64)
        m0, m1 = lf.homography_overlap(w, h, hm)
        cv2.imwrite(f"{OUT}/mask_a_{w}x{h}.png", m0.astype(np.uint8) * 255)
        cv2.imwrite(f"{OUT}/mask_b_{w}x{h}.png", m1.astype(np.uint8) * 255)
        boxes = []
        s = w / 1280
        for _ in range(20):
            bw, bh = rng.uniform(40, 90) * s, rng.uniform(120, 230) * s
            x0, y0 = rng.uniform(0, w - bw), rng.uniform(0.25 * h, h - bh)
            boxes.append([float(x0), float(y0), float(x0 + bw), float(y0 + bh)])
        with open(f"{OUT}/boxes_{w}x{h}.json", "w") as f:
            json.dump(boxes, f)
        print(f"{w}x{h}: mask a {m0.mean():.2f}, mask b {m1.mean():.2f}, box area {sum((b[2]-b[0])*(b[3]-b[1]) for b in boxes)/(w*h):.2f}")
    # the full-config random weights the Rust bench loads
    model = lf.build(lf.copy.deepcopy(lf.default_cfg), 5, lf.make_pair(640, 480)[:2], 8.0)
    torch.save({k: v.contiguous() for k, v in model.state_dict().items()}, f"{OUT}/loftr_outdoor_random.pt")


def run_all(rust_bin, runs):
    """Interleave kornia and candle runs, each in its own process under /usr/bin/time -v."""
    import re
    import subprocess

    plan = [
        ("640x480", "full", "full"),
        ("1280x720", "full", "full"),
        ("1280x720", "masked", "masked"),
        ("1280x720", "masked", "assoc"),
    ]
    rows = []
    for size, kmode, rmode in plan:
        for impl, cmd in (
            ("kornia", [sys.executable, os.path.abspath(__file__), "--dir", OUT, "--size", size, "--mode", kmode,
                        "--runs", str(runs)]),
            ("candle", [rust_bin, "--dir", OUT, "--size", size, "--mode", rmode, "--runs", str(runs)]),
        ):
            if impl == "kornia" and rmode == "assoc":
                continue
            p = subprocess.run(["/usr/bin/time", "-v"] + cmd, capture_output=True, text=True)
            line = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
            rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)
            r = json.loads(line[-1]) if line else {"impl": impl, "size": size, "mode": rmode, "error": p.stderr[-500:]}
            r["max_rss_mb"] = int(rss.group(1)) / 1024 if rss else None
            # CPU seconds of the whole process (model load included): robust to other load
            ut = re.search(r"User time \(seconds\): ([\d.]+)", p.stderr)
            st = re.search(r"System time \(seconds\): ([\d.]+)", p.stderr)
            r["cpu_s"] = float(ut.group(1)) + float(st.group(1)) if ut and st else None
            r["cmd"] = " ".join(cmd)
            print(json.dumps(r), flush=True)
            rows.append(r)
    with open(f"{OUT}/results.json", "w") as f:
        json.dump(rows, f, indent=1)


def main():
    global OUT
    ap = argparse.ArgumentParser()
    ap.add_argument("--prepare", action="store_true")
    ap.add_argument("--all", metavar="RUST_BENCH_BINARY")
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--mode", default="full", choices=["full", "masked"])
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--dir", default=OUT,
                    help="folder of the inputs and results (default $MVASSOC_LOFTR_BENCH_DIR, else target/loftr-bench)")
    a = ap.parse_args()
    OUT = a.dir
    if a.prepare:
        prepare()
        return
    if a.all:
        run_all(a.all, a.runs)
        return
    torch.set_num_threads(2)
    w, h = map(int, a.size.split("x"))
    cfg = lf.copy.deepcopy(lf.default_cfg)
    model = lf.LoFTR(pretrained=None, config=cfg)
    model.load_state_dict(torch.load(f"{OUT}/loftr_outdoor_random.pt"))
    model.eval()
    rd = lambda p: torch.from_numpy(cv2.imread(p, cv2.IMREAD_GRAYSCALE)).float()[None, None] / 255.0
    batch = {"image0": rd(f"{OUT}/a_{w}x{h}.png"), "image1": rd(f"{OUT}/b_{w}x{h}.png")}
    if a.mode == "masked":
        batch["mask0"] = torch.from_numpy(cv2.imread(f"{OUT}/mask_a_{w}x{h}.png", 0) > 127)[None]
        batch["mask1"] = torch.from_numpy(cv2.imread(f"{OUT}/mask_b_{w}x{h}.png", 0) > 127)[None]
    times = []
    for _ in range(a.runs):
        t = time.perf_counter()
        with torch.inference_mode():
            out = model(batch)
        times.append(time.perf_counter() - t)
    print(json.dumps({"impl": "kornia", "size": a.size, "mode": a.mode, "times_s": times,
                      "best_s": min(times), "matches": int(out["confidence"].numel()),
                      "torch": torch.__version__, "threads": torch.get_num_threads()}))


if __name__ == "__main__":
    main()
