#!/usr/bin/env python3
"""Where the pooled pairwise errors of `mvassoc associate --boxes` come from.

Usage (standard library only):

    python3 tools/detections_breakdown.py DATASET ASSOCIATE_OUT [--boxes DIR]

DATASET is a WILDTRACK-layout dataset with `annotations_positions/` and the
detections that were associated (default `DATASET/detections/C1.txt ...`,
MOTChallenge); ASSOCIATE_OUT is the `--out` folder of `mvassoc associate`
(its `identities.json`).

Every detection is labelled as docs/METHOD.md §5.2 does (matched to an
annotated box with IoU >= 0.5, else background; greedy on IoU here, the Hungarian
method in mvassoc, which can differ on a few ties). Then:

- false negatives (persons detected in both views of a pair but not paired)
  are split by whether either detection's bottom edge is cut (more than 10 %
  of the annotated box's height above the annotated bottom): a cut box's
  bottom is not the foot;
- false positives (predicted pairs that are not the same labelled person) are
  split into: two labelled persons; a background detection that lies mostly
  (>= 70 % of its area) inside the annotated box of its partner's person, i.e.
  the right person whose visible-part box overlaps the full annotated box by
  less than IoU 0.5 (counted as an FP by §5.2's scoring); a false alarm (a
  background detection inside no annotated box); other.
"""

import argparse
import collections
import glob
import json
import os


def iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    i = ix * iy
    u = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - i
    return i / u if u > 0 else 0.0


def inside(d, g):
    ix = max(0.0, min(d[2], g[2]) - max(d[0], g[0]))
    iy = max(0.0, min(d[3], g[3]) - max(d[1], g[1]))
    return ix * iy / max(1e-9, (d[2] - d[0]) * (d[3] - d[1]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("out")
    ap.add_argument("--boxes", default=None)
    a = ap.parse_args()
    boxes_dir = a.boxes or os.path.join(a.dataset, "detections")
    ids = json.load(open(os.path.join(a.out, "identities.json")))
    cams = ids["cameras"]
    gt = {}
    for f in glob.glob(os.path.join(a.dataset, "annotations_positions", "*.json")):
        gt[int(os.path.basename(f)[:-5])] = json.load(open(f))
    dets = collections.defaultdict(list)
    for c in cams:
        for line in open(os.path.join(boxes_dir, f"C{c}.txt")):
            v = line.strip().split(",")
            if len(v) < 6:
                continue
            x, y, w, h = map(float, v[2:6])
            dets[(int(float(v[0])), c)].append((x, y, x + w, y + h))
    fn_ = collections.Counter()
    fp = collections.Counter()
    tp = 0
    for fr in ids["frames"]:
        t = fr["frame"]
        gid = {}
        for p in fr["people"]:
            for c, b in p["boxes"].items():
                gid[(int(c), tuple(b))] = p["id"]
        label, cut, contained = {}, {}, {}
        for c in cams:
            g = [(p["personID"], (v["xmin"], v["ymin"], v["xmax"], v["ymax"]))
                 for p in gt.get(t, []) for v in p["views"] if v["viewNum"] == c - 1 and v["xmin"] != -1]
            d = dets[(t, c)]
            cand = sorted(((iou(x, y[1]), i, j) for i, x in enumerate(d) for j, y in enumerate(g)), reverse=True)
            used_d, used_g = set(), set()
            for s, i, j in cand:
                if s < 0.5:
                    break
                if i in used_d or j in used_g:
                    continue
                used_d.add(i)
                used_g.add(j)
                label[(c, d[i])] = g[j][0]
                gb = g[j][1]
                cut[(c, d[i])] = (gb[3] - d[i][3]) / max(1e-9, gb[3] - gb[1]) > 0.1
            for x in d:
                if (c, x) not in label:
                    best = max(g, key=lambda y: inside(x, y[1]), default=None)
                    contained[(c, x)] = best[0] if best is not None and inside(x, best[1]) >= 0.7 else None
        people = collections.defaultdict(dict)
        for (c, b), pid in label.items():
            people[pid][c] = b
        for pid, views in people.items():
            cs = sorted(views)
            for i in range(len(cs)):
                for j in range(i + 1, len(cs)):
                    ba, bb = views[cs[i]], views[cs[j]]
                    if gid.get((cs[i], ba)) == gid.get((cs[j], bb)):
                        tp += 1
                    else:
                        fn_["a box cut at the bottom" if cut[(cs[i], ba)] or cut[(cs[j], bb)] else "both boxes whole"] += 1
        for p in fr["people"]:
            bs = [(int(c), tuple(b)) for c, b in p["boxes"].items()]
            for i in range(len(bs)):
                for j in range(i + 1, len(bs)):
                    la, lb = label.get(bs[i]), label.get(bs[j])
                    if la is not None and la == lb:
                        continue
                    if la is not None and lb is not None:
                        fp["two labelled persons"] += 1
                        continue
                    ea = la if la is not None else contained.get(bs[i])
                    eb = lb if lb is not None else contained.get(bs[j])
                    if ea is not None and ea == eb:
                        fp["the right person, visible-part box with IoU < 0.5 to the annotation"] += 1
                    elif (la is None and contained.get(bs[i]) is None) or (lb is None and contained.get(bs[j]) is None):
                        fp["a false alarm"] += 1
                    else:
                        fp["other"] += 1
    print(f"true positives: {tp}")
    print(f"false negatives: {sum(fn_.values())}")
    for k, v in fn_.most_common():
        print(f"  {v:6d}  {k}")
    print(f"false positives: {sum(fp.values())}")
    for k, v in fp.most_common():
        print(f"  {v:6d}  {k}")


if __name__ == "__main__":
    main()
