#!/usr/bin/env python3
"""How well a box's colours tell its person from the neighbours (BENCHMARKS.md
"A stronger appearance"): the tracker compares a person's box with the tracks
of the step before in the same view, so for every detector box whose simulated
person also had a box in that view a step before, this measures whether that
box is nearer in colour than every other person's box of the step before that
lies within NEAR box heights of it (the people a tracker could confuse it with).

    tools/appearance_study.py [--near 1.5] DATASET [DATASET ...]

DATASET: a `mvassoc synth --detections` dataset (its `detections_full_body`
boxes and their `sources/`). Needs numpy and pillow. Prints, per descriptor,
rank-1 (the share of boxes whose own person's box is the nearest), the AUC of
own-person against neighbour distances, and their quartiles (`--near 1e9`: every
other person of the view):

- `median-rgb`: the per-channel RGB median of the torso (rows 20-50 % of the
  box) and of the legs (55-90 %), middle 40 % of the width; Euclidean distance
  of the six values (the descriptor before 2026-12-25);
- `hsv-stripes`: `mvassoc_assoc::appearance::Colours`, re-implemented here from
  its definition: 28-bin HSV histograms of head (0-20 %), torso and legs, mean
  Hellinger distance. The tracker's numbers in BENCHMARKS come from the Rust
  code itself; this script only compares descriptors.
"""
import argparse
import collections
import pathlib

import numpy as np
from PIL import Image

HUES, LEVELS, GREYS = 8, 3, 4
ROWS = [(0.0, 0.2), (0.2, 0.5), (0.55, 0.9)]
COLS = (0.3, 0.7)


def bins(px):
    """The histogram bin of each RGB pixel (N x 3 uint8), as appearance::bin."""
    rgb = px.astype(np.float32) / 255.0
    mx, mn = rgb.max(1), rgb.min(1)
    sat = np.where(mx > 0, (mx - mn) / np.maximum(mx, 1e-12), 0.0)
    d = np.maximum(mx - mn, 1e-12)
    r, g, b = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    h = np.where(mx == r, np.mod((g - b) / d, 6.0), np.where(mx == g, (b - r) / d + 2.0, (r - g) / d + 4.0))
    sector = np.minimum((h / 6.0 * HUES).astype(int), HUES - 1)
    level = np.minimum((mx * LEVELS).astype(int), LEVELS - 1)
    grey = HUES * LEVELS + np.minimum((mx * GREYS).astype(int), GREYS - 1)
    return np.where((sat < 0.25) | (mx < 0.15), grey, sector * LEVELS + level)


def region(img, box, rows):
    x, y, w, h = box
    x0, x1 = int(max(x + COLS[0] * w, 0)), int(max(min(x + COLS[1] * w, img.shape[1]), 0))
    y0, y1 = int(max(y + rows[0] * h, 0)), int(max(min(y + rows[1] * h, img.shape[0]), 0))
    if x1 <= x0 or y1 <= y0 or (x1 - x0) * (y1 - y0) < 4:
        return None
    return img[y0:y1, x0:x1].reshape(-1, 3)


def describe(img, box):
    parts = [region(img, box, r) for r in ROWS]
    if any(p is None for p in parts):
        return None
    med = np.concatenate([np.median(p, 0) for p in parts[1:]])
    hist = np.stack([np.bincount(bins(p), minlength=HUES * LEVELS + GREYS) / len(p) for p in parts])
    return {"median-rgb": med, "hsv-stripes": hist}


DIST = {
    "median-rgb": lambda a, b: float(np.linalg.norm(a - b)),
    "hsv-stripes": lambda a, b: float(np.mean(np.sqrt(np.maximum(1.0 - np.sqrt(a * b).sum(1), 0.0)))),
}


def boxes_of(ds, cam):
    """{frame: [(person, (x, y, w, h))]} of one camera's full-body detections."""
    d = pathlib.Path(ds) / "detections_full_body" / "sources" / f"C{cam}.txt"
    out = collections.defaultdict(list)
    if d.exists():
        for line in d.read_text().splitlines():
            f = line.split(",")
            if int(f[1]) >= 0:
                out[int(f[0])].append((int(f[1]), tuple(map(float, f[2:6]))))
    return out


def study(datasets, near):
    own = collections.defaultdict(list)
    other = collections.defaultdict(list)
    right = collections.Counter()
    counted = 0
    for ds in datasets:
        for cam in range(1, 8):
            per = boxes_of(ds, cam)
            frames = sorted(per)
            desc = {}
            for f in frames:
                img = np.asarray(Image.open(pathlib.Path(ds) / "Image_subsets" / f"C{cam}" / f"{f:08d}.png").convert("RGB"))
                desc[f] = [(q, b, describe(img, b)) for q, b in per[f]]
            for f0, f1 in zip(frames, frames[1:]):
                before = [(q, b, d) for q, b, d in desc[f0] if d is not None]
                for q, b, d in desc[f1]:
                    if d is None:
                        continue
                    mine = [x for x in before if x[0] == q]
                    cx, cy = b[0] + b[2] / 2, b[1] + b[3] / 2
                    rivals = [x for x in before if x[0] != q and np.hypot(x[1][0] + x[1][2] / 2 - cx, x[1][1] + x[1][3] / 2 - cy) <= near * b[3]]
                    if len(mine) != 1 or not rivals:
                        continue
                    counted += 1
                    for k, dist in DIST.items():
                        a = dist(d[k], mine[0][2][k])
                        r = [dist(d[k], x[2][k]) for x in rivals]
                        own[k].append(a)
                        other[k].extend(r)
                        right[k] += a < min(r)
    print(f"{counted} boxes with their person's box a step before and at least one neighbour within {near} box heights")
    for k in DIST:
        a, r = np.array(own[k]), np.array(other[k])
        # AUC: P(own < neighbour), by the rank-sum formula.
        allv = np.concatenate([a, r])
        ranks = allv.argsort().argsort() + 1.0
        auc = 1.0 - (ranks[: len(a)].sum() - len(a) * (len(a) + 1) / 2) / (len(a) * len(r))
        q = lambda v: "/".join(f"{x:.3g}" for x in np.percentile(v, [25, 50, 75]))
        print(f"{k:12s} rank-1 {100 * right[k] / counted:.1f} %  AUC {auc:.3f}  own {q(a)}  neighbours {q(r)}")
        if k == "hsv-stripes":
            # The log-likelihood ratio own : neighbour against the distance, by
            # 20 bins, fitted by a line where both have 10 or more: where it
            # crosses 0 and the distance over which it falls by 1 (the
            # tracker's APPEARANCE_MIDPOINT and APPEARANCE_WIDTH).
            edges = np.linspace(0.0, 1.0, 21)
            ha, _ = np.histogram(a, edges)
            hr, _ = np.histogram(r, edges)
            ok = (ha >= 10) & (hr >= 10)
            x = (edges[:-1] + edges[1:])[ok] / 2
            y = np.log((ha[ok] / len(a)) / (hr[ok] / len(r)))
            slope, icpt = np.polyfit(x, y, 1)
            print(f"{'':12s} log-likelihood ratio 0 at d = {-icpt / slope:.3f}, falls by 1 every {-1 / slope:.3f} ({ok.sum()} bins)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--near", type=float, default=1.5)
    ap.add_argument("datasets", nargs="+")
    a = ap.parse_args()
    study(a.datasets, a.near)
