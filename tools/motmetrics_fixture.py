#!/usr/bin/env python3
"""IDF1 and ID switches as py-motmetrics computes them, for the parity test of
`mvassoc_assoc::global_eval::identity_scores` (crates/assoc/tests/motmetrics_parity.rs).

Run it in a virtual environment outside the repository ($VENV, any folder):

    python3 -m venv $VENV && $VENV/bin/pip install motmetrics==1.4.0 "numpy<2" "pandas<2.3"   # motmetrics 1.4 uses np.asfarray
    $VENV/bin/python tools/motmetrics_fixture.py [--out fixtures/motmetrics-identity.json]

It scripts a few sequences (seeded, deterministic): people walking as boxes,
a tracker's output with identity swaps, fragmentations, missed boxes, jittered
boxes (some below IoU 0.5), and false alarms. For each sequence it writes the
frames and py-motmetrics' IDF1, IDP, IDR, IDTP, IDFP, IDFN and number of
switches, with IoU distances and max_iou 0.5 as `mm.distances.iou_matrix`.
"""

import argparse
import json
import os

import motmetrics as mm
import numpy as np


def sequence(seed, frames=40, people=8):
    rng = np.random.default_rng(seed)
    start = rng.uniform(0, 600, size=(people, 2))
    vel = rng.uniform(-6, 6, size=(people, 2))
    size = rng.uniform([30, 80], [60, 160], size=(people, 2))
    # The tracker's id for each person; swaps and fragmentations change it.
    hyp_id = list(range(100, 100 + people))
    next_id = 100 + people
    out = []
    for t in range(frames):
        gt, hyp = [], []
        if t > 0 and rng.random() < 0.15:
            a, b = rng.choice(people, 2, replace=False)
            hyp_id[a], hyp_id[b] = hyp_id[b], hyp_id[a]
        if t > 0 and rng.random() < 0.1:
            a = rng.integers(people)
            hyp_id[a] = next_id
            next_id += 1
        for p in range(people):
            if rng.random() < 0.08:
                continue  # not in the ground truth this frame
            x, y = start[p] + vel[p] * t
            w, h = size[p]
            box = [float(x), float(y), float(x + w), float(y + h)]
            gt.append([p + 1, box])
            if rng.random() < 0.1:
                continue  # missed by the tracker
            j = rng.normal(0, 0.12 if rng.random() < 0.2 else 0.03, size=4) * np.array([w, h, w, h])
            hyp.append([hyp_id[p], [float(box[0] + j[0]), float(box[1] + j[1]), float(box[2] + j[2]), float(box[3] + j[3])]])
        if rng.random() < 0.3:
            x, y = rng.uniform(0, 600, size=2)
            hyp.append([900 + t, [float(x), float(y), float(x + 40), float(y + 100)]])
        # Keep the hypothesis boxes well-formed.
        hyp = [[i, [b[0], b[1], max(b[2], b[0] + 1), max(b[3], b[1] + 1)]] for i, b in hyp]
        out.append({"truth": gt, "predicted": hyp})
    return out


def score(frames):
    acc = mm.MOTAccumulator(auto_id=True)
    for f in frames:
        g = np.array([[b[0], b[1], b[2] - b[0], b[3] - b[1]] for _, b in f["truth"]]).reshape(-1, 4)
        h = np.array([[b[0], b[1], b[2] - b[0], b[3] - b[1]] for _, b in f["predicted"]]).reshape(-1, 4)
        d = mm.distances.iou_matrix(g, h, max_iou=0.5)
        acc.update([i for i, _ in f["truth"]], [i for i, _ in f["predicted"]], d)
    mh = mm.metrics.create()
    s = mh.compute(acc, metrics=["idf1", "idp", "idr", "idtp", "idfp", "idfn", "num_switches"], name="x")
    return {k: float(s[k].iloc[0]) for k in s.columns}


def main():
    ap = argparse.ArgumentParser()
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--out", default=os.path.join(here, "..", "fixtures", "motmetrics-identity.json"))
    a = ap.parse_args()
    cases = []
    for seed in range(6):
        frames = sequence(seed)
        cases.append({"seed": seed, "frames": frames, "expected": score(frames)})
    doc = {"generator": "tools/motmetrics_fixture.py", "motmetrics": mm.__version__, "max_iou": 0.5, "cases": cases}
    with open(a.out, "w") as f:
        json.dump(doc, f, separators=(",", ":"))
    for c in cases:
        print(c["seed"], c["expected"])


if __name__ == "__main__":
    main()
