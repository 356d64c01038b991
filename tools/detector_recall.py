#!/usr/bin/env python3
"""A detector's recall and precision per view at IoU 0.5 against a dataset's
annotations, recall by annotated box height (BENCHMARKS.md "Person detector").

    tools/detector_recall.py DATASET DETS [--json OUT]

DATASET: a WILDTRACK-layout folder (annotations_positions/*.json); DETS: the
MOTChallenge files C1.txt ... that `mvassoc detect` writes. Each frame and view
is matched greedily by IoU (best pairs first, one-to-one, IoU >= 0.5), as the
detection scoring of docs/METHOD.md §5.2. Annotated boxes are those inside the
image at least in part (WILDTRACK marks absent views with -1).

When DATASET has `visibility.csv` (written by `mvassoc synth`: the visible
fraction of every boxed person), it also gives issue 28's yardstick per view:
the recall of the people at least 80 px tall and at least 70 % visible.
"""
import json, os, sys
from collections import defaultdict

BINS = [(0, 40), (40, 80), (80, 160), (160, 320), (320, 100000)]


def iou(a, b):
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    i = iw * ih
    u = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - i
    return i / u if u > 0 else 0.0


def main():
    if len(sys.argv) < 3:
        print(__doc__)
        return 2
    ds, dets = sys.argv[1], sys.argv[2]
    out = sys.argv[sys.argv.index("--json") + 1] if "--json" in sys.argv else None
    ann_dir = os.path.join(ds, "annotations_positions")
    truth = defaultdict(list)  # (frame, view) -> boxes
    for name in sorted(os.listdir(ann_dir)):
        frame = int(os.path.splitext(name)[0])
        for p in json.load(open(os.path.join(ann_dir, name))):
            for v in p["views"]:
                if v["xmax"] >= 0 and v["xmin"] >= 0 and v["xmax"] > v["xmin"]:
                    truth[(frame, v["viewNum"])].append((v["xmin"], v["ymin"], v["xmax"], v["ymax"], p["personID"]))
    visible = {}  # (frame, view, personID) -> visible fraction
    vis_path = os.path.join(ds, "visibility.csv")
    if os.path.exists(vis_path):
        for line in open(vis_path).read().splitlines()[1:]:
            f, c, pid, frac = line.split(",")
            visible[(int(f), int(c) - 1, int(pid))] = float(frac)
    views = sorted({v for _, v in truth} | set(range(7)))
    found = defaultdict(list)
    for v in views:
        path = os.path.join(dets, f"C{v + 1}.txt")
        if not os.path.exists(path):
            continue
        for line in open(path):
            c = line.strip().split(",")
            if len(c) >= 7:
                f, x, y, w, h = int(float(c[0])), *map(float, c[2:6])
                found[(f, v)].append((x, y, x + w, y + h))
    frames = sorted({f for f, _ in truth})
    per_view = {}
    by_height = {b: [0, 0] for b in BINS}
    total = [0, 0, 0]  # tp, truth, detections
    yard = {}  # view -> [found, boxes] of the people >= 80 px and >= 70 % visible
    for v in views:
        tp = nt = nd = 0
        yard[v + 1] = [0, 0]
        for f in frames:
            t, d = truth.get((f, v), []), found.get((f, v), [])
            pairs = sorted(((iou(a, b), i, j) for i, a in enumerate(t) for j, b in enumerate(d)), reverse=True)
            ut, ud, hit = set(), set(), set()
            for s, i, j in pairs:
                if s < 0.5:
                    break
                if i not in ut and j not in ud:
                    ut.add(i); ud.add(j); hit.add(i)
            tp += len(hit); nt += len(t); nd += len(d)
            for i, a in enumerate(t):
                h = a[3] - a[1]
                if h >= 80 and visible.get((f, v, a[4]), 0.0) >= 0.7:
                    yard[v + 1][0] += i in hit
                    yard[v + 1][1] += 1
                for b in BINS:
                    if b[0] <= h < b[1]:
                        by_height[b][1] += 1
                        by_height[b][0] += i in hit
        per_view[v + 1] = {"recall": tp / nt if nt else None, "precision": tp / nd if nd else None, "annotated": nt, "detections": nd}
        total = [total[0] + tp, total[1] + nt, total[2] + nd]
    print("| view | annotated | detections | recall % | precision % |")
    print("|---|---|---|---|---|")
    pct = lambda x: "-" if x is None else f"{100 * x:.1f}"
    for v, r in per_view.items():
        print(f"| C{v} | {r['annotated']} | {r['detections']} | {pct(r['recall'])} | {pct(r['precision'])} |")
    print(f"| all | {total[1]} | {total[2]} | {pct(total[0] / total[1] if total[1] else None)} | {pct(total[0] / total[2] if total[2] else None)} |")
    print()
    print("| annotated box height px | boxes | recall % |")
    print("|---|---|---|")
    for b, (hit, n) in by_height.items():
        print(f"| {b[0]}-{b[1] if b[1] < 100000 else ''} | {n} | {pct(hit / n if n else None)} |")
    if visible:
        print()
        print("| view | people >= 80 px, >= 70 % visible | found | recall % |")
        print("|---|---|---|---|")
        for v, (hit, n) in yard.items():
            print(f"| C{v} | {n} | {hit} | {pct(hit / n if n else None)} |")
        hit, n = sum(x[0] for x in yard.values()), sum(x[1] for x in yard.values())
        print(f"| all | {n} | {hit} | {pct(hit / n if n else None)} |")
    if out:
        json.dump({"per_view": per_view, "by_height": {f"{b[0]}-{b[1]}": {"boxes": n, "found": hit} for b, (hit, n) in by_height.items()},
                   "visible_80px_70pct": {f"C{v}": {"boxes": n, "found": hit} for v, (hit, n) in yard.items()} if visible else None}, open(out, "w"), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
