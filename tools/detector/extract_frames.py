"""Extract frames of a video as PNG by sequential decoding (no seeking), for the
CenterNet reference fixtures. Needs opencv-python-headless (install it in a venv
outside the repository, see tools/detector/README.md).

    python extract_frames.py VIDEO OUTDIR [FRAME ...]     (default frames: 0 100 200 300)

Writes OUTDIR/<video stem>_<NNN>.png. cv2 decodes to BGR and imwrite stores it as an
RGB PNG, so the PNG holds the true colours.
"""
import os
import sys

import cv2


def main() -> int:
    if len(sys.argv) < 3:
        print(__doc__)
        return 2
    src, out_dir = sys.argv[1], sys.argv[2]
    want = {int(a) for a in sys.argv[3:]} or {0, 100, 200, 300}
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.splitext(os.path.basename(src))[0]
    cap = cv2.VideoCapture(src)
    if not cap.isOpened():
        print(f"cannot open {src}")
        return 1
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode("ascii", "replace")
    print(f"{src}: fourcc {fourcc}, {int(cap.get(cv2.CAP_PROP_FRAME_COUNT))} frames, "
          f"{cap.get(cv2.CAP_PROP_FPS)} fps, cv2 {cv2.__version__}")
    i = 0
    while want:
        ok, frame = cap.read()
        if not ok:
            break
        if i in want:
            path = os.path.join(out_dir, f"{stem}_{i:03d}.png")
            cv2.imwrite(path, frame)
            print(f"wrote {path} {frame.shape[1]}x{frame.shape[0]}")
            want.discard(i)
        i += 1
    if want:
        print(f"video ended before frames {sorted(want)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
