#!/usr/bin/env python3
"""How often a learned matcher's person-to-person correspondences are right
(issue 28's yardstick): over the paper's eight camera pairs, of the
correspondences whose point in view A lies in exactly one annotated person's
box and whose point in view B lies in some annotated person's box, the share
that land in the same person's box in B.

    tools/person_matches.py DATASET [--matchers xfeat,aliked-lightglue]
        [--frames 3] [--size 1280x720] [--mvassoc target/release/mvassoc]
        [--json OUT]

Each pair and frame is matched by `mvassoc match` on the dataset's images
(resized to --size for the matcher, points given back in native pixels);
the annotations are DATASET/annotations_positions/*.json. Prints a table per
matcher (per pair: person-to-person correspondences, share right) and the
pooled share; --json writes the same numbers.
"""
import json, os, subprocess, sys, tempfile

PAIRS = [(1, 4), (1, 7), (4, 7), (1, 6), (5, 7), (6, 7), (2, 3), (5, 6)]


def arg(name, default):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


def boxes_of(ann, view):
    out = []
    for p in ann:
        for v in p["views"]:
            if v["viewNum"] == view and v["xmax"] >= 0 and v["xmax"] > v["xmin"]:
                out.append((p["personID"], v["xmin"], v["ymin"], v["xmax"], v["ymax"]))
    return out


def inside(boxes, x, y):
    return [pid for pid, x0, y0, x1, y1 in boxes if x0 <= x <= x1 and y0 <= y <= y1]


def main():
    if len(sys.argv) < 2 or sys.argv[1].startswith("-"):
        print(__doc__)
        return 2
    ds = sys.argv[1]
    matchers = arg("--matchers", "xfeat,aliked-lightglue").split(",")
    nframes = int(arg("--frames", "3"))
    size = arg("--size", "1280x720")
    exe = arg("--mvassoc", os.environ.get("MVASSOC_BIN", "target/release/mvassoc"))
    out = arg("--json", None)
    ann_dir = os.path.join(ds, "annotations_positions")
    frames = sorted(int(os.path.splitext(n)[0]) for n in os.listdir(ann_dir) if n.endswith(".json"))[:nframes]
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        for m in matchers:
            rows = {}
            for a, b in PAIRS:
                right = total = 0
                for f in frames:
                    ann = json.load(open(os.path.join(ann_dir, f"{f:08d}.json")))
                    ia = os.path.join(ds, "Image_subsets", f"C{a}", f"{f:08d}.png")
                    ib = os.path.join(ds, "Image_subsets", f"C{b}", f"{f:08d}.png")
                    path = os.path.join(tmp, "m.json")
                    subprocess.run([exe, "match", "--matcher", m, "--image-a", ia, "--image-b", ib, "--size", size, "--out", path],
                                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                    mt = json.load(open(path))
                    ba, bb = boxes_of(ann, a - 1), boxes_of(ann, b - 1)
                    for (xa, ya), (xb, yb) in zip(mt["keypoints_a"], mt["keypoints_b"]):
                        pa = inside(ba, xa, ya)
                        if len(pa) != 1:
                            continue
                        pb = inside(bb, xb, yb)
                        if not pb:
                            continue
                        total += 1
                        right += pa[0] in pb
                rows[f"{a},{b}"] = {"person_to_person": total, "right": right}
            result[m] = rows
            print(f"\n{m} ({len(frames)} frames, matched at {size})\n")
            print("| pair | person-to-person correspondences | right % |")
            print("|---|---|---|")
            for pair, r in rows.items():
                pct = f"{100 * r['right'] / r['person_to_person']:.1f}" if r["person_to_person"] else "-"
                print(f"| {pair} | {r['person_to_person']} | {pct} |")
            t, r = sum(x["person_to_person"] for x in rows.values()), sum(x["right"] for x in rows.values())
            print(f"| all | {t} | {100 * r / t:.1f} |" if t else "| all | 0 | - |")
    if out:
        json.dump(result, open(out, "w"), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
