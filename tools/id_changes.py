#!/usr/bin/env python3
"""Why identities change: every step where a simulated person's boxes change id.

    tools/id_changes.py DATASET BOXES RUN

DATASET: a `mvassoc synth --detections` dataset; BOXES: its detection folder
(`detections` or `detections_full_body`, whose `sources/` give each box's
simulated person); RUN: the `mvassoc associate --boxes BOXES` output folder.
For each step and person whose group's id differs from the id its group had a
step before, says what became of the old id (unused: the track was not
continued; taken by the same person's other group: the person was split; by
another person or a false alarm) and whether the new id was fresh. Then the
steps where a person's group moved farther than the tracker's gate, and how
many of those involved a group seen in one view (BENCHMARKS "What breaks a
track").
"""
import collections
import json
import math
import sys


def sources(ds, boxes):
    src = {}
    for c in range(1, 8):
        try:
            lines = open(f"{ds}/{boxes}/sources/C{c}.txt")
        except FileNotFoundError:
            continue
        for line in lines:
            f = line.split(",")
            src[(c, int(f[0]), round(float(f[2]), 1), round(float(f[3]), 1))] = int(f[1])
    return src


def main(ds, boxes, run, gate=175.0):
    src = sources(ds, boxes)
    frames = []
    for fr in json.load(open(f"{run}/identities.json"))["frames"]:
        groups = {}
        for p in fr["people"]:
            who = [src.get((int(c), fr["frame"], round(b[0], 1), round(b[1], 1)), -9) for c, b in p["boxes"].items()]
            groups[p["id"]] = (collections.Counter(who).most_common(1)[0][0], p["ground"], len(who))
        frames.append(groups)
    kinds = collections.Counter()
    jumps = collections.Counter()
    for t in range(1, len(frames)):
        before = {}
        for i, (q, pos, n) in frames[t - 1].items():
            before.setdefault(q, (i, pos, n))
        for i, (q, pos, n) in frames[t].items():
            if q < 0 or q not in before:
                continue
            i0, pos0, n0 = before[q]
            if pos and pos0 and math.dist(pos, pos0) > gate:
                jumps["one view" if min(n, n0) == 1 else "several views"] += 1
            if i0 == i:
                continue
            now = frames[t].get(i0)
            if now is None:
                kind = "old id unused"
            elif now[0] == q:
                kind = "old id taken by the same person's other group"
            elif now[0] < 0:
                kind = "old id taken by a false alarm"
            else:
                kind = "old id taken by another person"
            kind += "; new id fresh" if i not in frames[t - 1] else "; new id was another's a step before"
            kinds[kind] += 1
    for k, v in kinds.most_common():
        print(f"{v}\t{k}")
    print(f"steps where a person's group moved more than {gate:.0f} units: {dict(jumps)}")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__.strip().splitlines()[2].strip())
    main(*sys.argv[1:])
