#!/usr/bin/env python3
"""Make the demo trajectory pair embedded in `gyslam demo` (examples/demo/).

A hand-held RGB-D camera walking a loop around a desk for 40 s (ground truth at 100 Hz, like a
motion-capture system), and an estimate at 30 Hz in its own world frame (starting at identity,
as ORB-SLAM writes it) with slow drift, jitter and a 4 ms clock offset. Deterministic (seed 42).
Our own synthetic data, so it may ship with the project.
"""
import numpy as np
from scipy.spatial.transform import Rotation as R

rng = np.random.default_rng(42)


def gt_pose(t):
    # A 1.2 m x 0.8 m loop at ~1.4 m height with bobbing, the camera looking at the loop centre.
    a = 2 * np.pi * t / 40.0
    p = np.array([1.2 * np.cos(a) + 0.1 * np.sin(3 * a), 0.8 * np.sin(a), 1.4 + 0.05 * np.sin(7 * a)])
    target = np.array([0.0, 0.0, 0.8])
    z = target - p
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rot = R.from_matrix(np.column_stack([x, y, z])) * R.from_rotvec([0.03 * np.sin(5 * a), 0.02 * np.cos(4 * a), 0.0])
    return p, rot


def write(path, rows, header):
    with open(path, "w") as f:
        f.write(header)
        for t, p, q in rows:
            f.write(f"{t:.6f} {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}\n")


t0 = 1700000000.0
gt_rows = []
for k in range(4000):
    t = k / 100.0
    p, rot = gt_pose(t)
    gt_rows.append((t0 + t, p, rot.as_quat()))
write("examples/demo/groundtruth.txt", gt_rows, "# ground truth trajectory (synthetic, gyslam demo)\n# timestamp tx ty tz qx qy qz qw\n")

p0, r0 = gt_pose(0.0)
est_rows = []
drift = np.zeros(3)
yaw_drift = 0.0
for k in range(1200):
    t = k / 30.0 + 0.004
    p, rot = gt_pose(t - 0.004)
    drift += rng.normal(0, 0.0004, 3) + np.array([0.00012, -0.00005, 0.0])
    yaw_drift += rng.normal(0, 0.0002) + 0.00003
    noisy_rot = R.from_rotvec([0, 0, yaw_drift]) * rot * R.from_rotvec(rng.normal(0, 0.002, 3))
    noisy_p = p + drift + rng.normal(0, 0.003, 3)
    # Express in the estimate's own world: the first camera frame.
    rel_rot = r0.inv() * noisy_rot
    rel_p = r0.inv().apply(noisy_p - p0)
    est_rows.append((t0 + t, rel_p, rel_rot.as_quat()))
write("examples/demo/estimate.txt", est_rows, "# estimated trajectory (synthetic drift + noise, gyslam demo)\n")
