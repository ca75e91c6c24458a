#!/usr/bin/env python3
"""How often OpenCV's EPnP misses the pose from exact correspondences, by the number of points.

The draws follow gy-geom's pnp tests: points uniform in a 2 x 2 x 2 m box 1-3 m in front of
the camera, seen by a camera at a fixed pose, normalised image coordinates without noise. A
pose more than 1 mm from the truth is a miss. gyslam's relocalisation samples 5
correspondences per RANSAC hypothesis because of what this shows for 4 (see gy-geom's `epnp`).

Usage: python3 bench/epnp_minimal_set_opencv.py [--draws 1000]
Needs: pip install opencv-python-headless scipy numpy
"""
import argparse

import cv2
import numpy as np
from scipy.spatial.transform import Rotation


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=1000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    rot = Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_matrix()
    t = np.array([0.2, -0.1, 0.5])
    print(f"OpenCV {cv2.__version__}, SOLVEPNP_EPNP, {args.draws} exact draws per size")
    for n in [4, 5, 6, 8]:
        misses = 0
        for _ in range(args.draws):
            pc = np.stack([rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), 2 + rng.uniform(-1, 1, n)], 1)
            pw = (rot.T @ (pc - t).T).T
            img = pc[:, :2] / pc[:, 2:3]
            ok, _, tv = cv2.solvePnP(pw, img, np.eye(3), None, flags=cv2.SOLVEPNP_EPNP)
            if not ok or np.linalg.norm(tv.ravel() - t) > 1e-3:
                misses += 1
        print(f"{n} points: {misses} of {args.draws} poses off by more than 1 mm ({100 * misses / args.draws:.0f}%)")


if __name__ == "__main__":
    main()
