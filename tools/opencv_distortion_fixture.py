#!/usr/bin/env python3
"""Writes fixtures/opencv-distortion.json: OpenCV's own projections and
undistortions for three distorted cameras, the reference of the parity test
crates/geometry/tests/opencv_distortion.rs (issue 11, item 4).

Run it in a virtual environment outside the repository ($VENV, any folder):

    python3 -m venv $VENV
    $VENV/bin/pip install numpy opencv-python-headless
    $VENV/bin/python tools/opencv_distortion_fixture.py [--out fixtures/opencv-distortion.json]

Cameras (1920x1080, OpenCV's 5-coefficient model k1, k2, p1, p2, k3):
  - "wildtrack-like": WILDTRACK C1's intrinsics and pose with a moderate barrel
    distortion of the kind its calibrations/intrinsic_original has;
  - "strong-barrel": a wide lens (f = 1000 px) with strong barrel distortion;
  - "pincushion-tangential": mild pincushion with tangential terms.

Per camera the fixture holds K, dist, rvec, tvec, and
  - world points and their cv2.projectPoints pixels (all inside the image);
  - distorted pixels (a grid over the whole image, corners included) with
    cv2.undistortPoints(P=K) under its default criteria (5 iterations) and
    cv2.undistortPointsIter(P=K) with tight criteria (EPS 1e-12 px or 1000
    iterations; OpenCV 5 has no undistortPointsIter and takes the criteria in
    cv2.undistortPoints itself), and the number of pixels where the tight iteration did not
    reach 1e-6 px (OpenCV's fixed-point iteration can stall near the corners
    of a strong barrel lens; those are compared by round trip instead).
"""

import argparse
import json
import os

import cv2
import numpy as np

W, H = 1920, 1080

CAMERAS = [
    {
        "name": "wildtrack-like",
        "K": [[1743.4478759765625, 0.0, 934.5202026367188], [0.0, 1735.1566162109375, 444.3987731933594], [0.0, 0.0, 1.0]],
        "dist": [-0.26, 0.08, 0.0012, -0.0007, -0.01],
        "rvec": [1.759099006652832, 0.46710100769996643, -0.331699013710022],
        "tvec": [-525.8941650390625, 45.40763473510742, 986.7235107421875],
    },
    {
        "name": "strong-barrel",
        "K": [[1000.0, 0.0, 962.0], [0.0, 1002.0, 537.0], [0.0, 0.0, 1.0]],
        "dist": [-0.4, 0.15, 0.0005, 0.0003, 0.0],
        "rvec": [1.9, 0.3, -0.2],
        "tvec": [-200.0, 150.0, 800.0],
    },
    {
        "name": "pincushion-tangential",
        "K": [[1400.0, 0.0, 955.0], [0.0, 1398.0, 545.0], [0.0, 0.0, 1.0]],
        "dist": [0.06, -0.02, 0.0015, -0.002, 0.004],
        "rvec": [1.6, -0.5, 0.4],
        "tvec": [300.0, -100.0, 1200.0],
    },
]


def undistort_tight(px, K, dist, P):
    """cv2.undistortPointsIter (OpenCV 4) or cv2.undistortPoints with criteria
    (OpenCV 5, which folded the former into the latter)."""
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 1000, 1e-12)
    if hasattr(cv2, "undistortPointsIter"):
        return cv2.undistortPointsIter(px, K, dist, None, P, crit)
    return cv2.undistortPoints(px, K, dist, None, None, P, crit)


def world_points(cam, rng):
    """World points whose projections cover the image, corners included."""
    K = np.array(cam["K"])
    R, _ = cv2.Rodrigues(np.array(cam["rvec"]))
    t = np.array(cam["tvec"])
    dist = np.array(cam["dist"])
    # Undistort a pixel grid (tightly) to get normalized directions that land
    # inside the image, then put them at random depths.
    us = np.linspace(0.0, W - 1.0, 9)
    vs = np.linspace(0.0, H - 1.0, 6)
    px = np.array([[u, v] for v in vs for u in us], dtype=np.float64).reshape(-1, 1, 2)
    n = undistort_tight(px, K, dist, None).reshape(-1, 2)
    n = n + rng.normal(0.0, 0.01, n.shape)
    depth = rng.uniform(300.0, 3000.0, len(n))
    xc = np.column_stack([n[:, 0] * depth, n[:, 1] * depth, depth])
    xw = (R.T @ (xc - t).T).T
    pix, _ = cv2.projectPoints(xw.reshape(-1, 1, 3), np.array(cam["rvec"]), t, K, dist)
    pix = pix.reshape(-1, 2)
    keep = (pix[:, 0] > -0.5) & (pix[:, 0] < W - 0.5) & (pix[:, 1] > -0.5) & (pix[:, 1] < H - 0.5)
    return xw[keep], pix[keep]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--out", default=os.path.join(here, "..", "fixtures", "opencv-distortion.json"))
    args = ap.parse_args()
    rng = np.random.default_rng(11)
    out = {"generator": "tools/opencv_distortion_fixture.py", "opencv": cv2.__version__, "image_size": [W, H], "cameras": []}
    for cam in CAMERAS:
        K = np.array(cam["K"])
        dist = np.array(cam["dist"])
        xw, proj = world_points(cam, rng)
        us = np.concatenate([[0.0, 1.0], np.linspace(0.0, W - 1.0, 13)[1:-1], [W - 2.0, W - 1.0]])
        vs = np.concatenate([[0.0, 1.0], np.linspace(0.0, H - 1.0, 9)[1:-1], [H - 2.0, H - 1.0]])
        px = np.array([[u, v] for v in vs for u in us], dtype=np.float64)
        default = cv2.undistortPoints(px.reshape(-1, 1, 2), K, dist, P=K).reshape(-1, 2)
        tight = undistort_tight(px.reshape(-1, 1, 2), K, dist, K).reshape(-1, 2)
        # How well the tight iteration converged: reproject it.
        n = np.column_stack([(tight[:, 0] - K[0, 2]) / K[0, 0], (tight[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(tight))])
        back, _ = cv2.projectPoints(n.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, dist)
        resid = np.linalg.norm(back.reshape(-1, 2) - px, axis=1)
        out["cameras"].append(
            {
                **cam,
                "world": xw.tolist(),
                "projected": proj.tolist(),
                "distorted": px.tolist(),
                "undistorted_default": default.tolist(),
                "undistorted_tight": tight.tolist(),
                "tight_residual_px": resid.tolist(),
                "default_vs_tight_max_px": float(np.max(np.linalg.norm(default - tight, axis=1))),
            }
        )
        print(
            f"{cam['name']}: {len(xw)} world points, {len(px)} pixels; default vs tight undistortPoints: "
            f"max {np.max(np.linalg.norm(default - tight, axis=1)):.4f} px; tight residual max {resid.max():.2e} px"
        )
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print("wrote", os.path.normpath(args.out))


if __name__ == "__main__":
    main()
