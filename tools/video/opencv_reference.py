#!/usr/bin/env python3
"""The independent decoder's view of a video: OpenCV (its own FFmpeg build,
opencv-python-headless pinned in tools/ensure_detector_frames.sh) decodes
every frame of FILE; per frame we keep its time (CAP_PROP_POS_MSEC) and
seven numbers that say which picture it is: the R, G, B means and the grey
mean of each image quadrant. `mvassoc ingest --every 1` must give the same
count, times and numbers (crates/video/tests/vtest.rs).

Why numbers and not checksums: OpenCV's decoder and Debian's FFmpeg 5.1
differ by one or two levels on a few pixels of some frames (measured on
vtest.avi: at most 2, on about 1 pixel in 40,000), so the frames' hashes
differ while the pictures are the same. Neighbouring frames differ far more
than that (the smallest distance between neighbours is printed).

usage: opencv_reference.py FILE OUT.json
"""
import hashlib
import json
import sys

import cv2
import numpy as np


def stats(rgb):
    h, w, _ = rgb.shape
    grey = rgb.astype(np.float64).mean(axis=2)
    quads = [grey[:h // 2, :w // 2], grey[:h // 2, w // 2:], grey[h // 2:, :w // 2], grey[h // 2:, w // 2:]]
    return [float(rgb[:, :, c].mean()) for c in range(3)] + [float(q.mean()) for q in quads]


def main():
    src, out = sys.argv[1], sys.argv[2]
    cap = cv2.VideoCapture(src)
    if not cap.isOpened():
        sys.exit(f"{src}: OpenCV cannot open it")
    frames = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        # After the read it is the frame's own time (before, the previous one's).
        t = cap.get(cv2.CAP_PROP_POS_MSEC)
        frames.append([round(t, 3)] + [round(v, 4) for v in stats(bgr[:, :, ::-1])])
    h = hashlib.sha256(open(src, "rb").read()).hexdigest()
    s = np.array([f[1:] for f in frames])
    gap = np.abs(np.diff(s, axis=0)).max(axis=1)
    print(f"{len(frames)} frames; neighbours differ by {gap.min():.4f} at least (max of the 7 numbers)", file=sys.stderr)
    doc = {
        "source": src.rsplit("/", 1)[-1],
        "source_sha256": h,
        "decoder": f"OpenCV {cv2.__version__}",
        "fps": cap.get(cv2.CAP_PROP_FPS),
        "size": [int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))],
        "columns": ["pos_ms", "r", "g", "b", "grey_top_left", "grey_top_right", "grey_bottom_left", "grey_bottom_right"],
        "smallest_neighbour_distance": round(float(gap.min()), 4),
        "frames": frames,
    }
    with open(out, "w") as f:
        f.write("{\n")
        for k in ["source", "source_sha256", "decoder", "fps", "size", "columns", "smallest_neighbour_distance"]:
            f.write(f"  {json.dumps(k)}: {json.dumps(doc[k])},\n")
        f.write('  "frames": [\n')
        f.write(",\n".join("    " + json.dumps(r) for r in frames))
        f.write("\n  ]\n}\n")


if __name__ == "__main__":
    main()
