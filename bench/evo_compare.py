#!/usr/bin/env python3
"""Held-out agreement and speed of `gyslam eval` against evo (pip install evo==1.38.1).

1. Agreement: makes seeded random trajectory pairs that the unit tests never saw (different
   rates, clock offsets, drift, noise, scale, repeated reference stamps), evaluates each with
   evo's Python API (the code paths of evo_ape / evo_rpe) and with `gyslam eval ... --json`, and
   reports the largest relative difference over all statistics.
2. Speed: times the evo_ape / evo_rpe command lines and gyslam's on the same files (median of
   repeated runs, side by side, so machine noise hits both).

Usage: python3 bench/evo_compare.py [--gyslam target/release/gyslam] [--pairs 12] [--runs 7]
       [--timing-ref REF --timing-est EST] [--out bench/out]
Writes OUT/evo_compare.json and OUT/evo_compare.png.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy.spatial.transform import Rotation as R
from evo.core import metrics, sync
from evo.tools import file_interface

STATS = ["rmse", "mean", "median", "std", "min", "max", "sse"]


def write_tum(path, stamps, pos, quat_xyzw):
    with open(path, "w") as f:
        for t, p, q in zip(stamps, pos, quat_xyzw):
            f.write(f"{t:.6f} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}\n")


def make_pair(rng, folder, k):
    """A smooth random camera path (ground truth, 100 Hz) and a noisy, drifting estimate."""
    duration = rng.uniform(8, 40)
    n_gt = int(duration * 100)
    t0 = 1.3e9 + rng.uniform(0, 1e8)
    t = np.arange(n_gt) / 100.0
    freqs = rng.uniform(0.02, 0.4, size=(3, 3))
    amps = rng.uniform(0.1, 2.0, size=(3, 3))
    pos = sum(amps[:, i][None, :] * np.sin(2 * np.pi * freqs[:, i][None, :] * t[:, None] + rng.uniform(0, 6)) for i in range(3))
    rotvec = np.stack([0.6 * np.sin(2 * np.pi * rng.uniform(0.02, 0.2) * t + rng.uniform(0, 6)) for _ in range(3)], axis=1)
    rot = R.from_rotvec(rotvec)
    gt_stamps = t0 + t
    if k % 3 == 0:  # repeated stamps, as in TUM fr2/desk ground truth
        for i in rng.choice(np.arange(1, n_gt - 1), size=3, replace=False):
            gt_stamps[i] = gt_stamps[i - 1]
    gt_path = os.path.join(folder, f"gt_{k}.txt")
    write_tum(gt_path, gt_stamps, pos, rot.as_quat())

    rate = rng.choice([15.0, 30.0, 33.3])
    offset = rng.choice([0.0, 0.003, -0.004])
    est_t = np.arange(0, duration - 0.1, 1.0 / rate)
    idx = np.clip(np.round(est_t * 100).astype(int), 0, n_gt - 1)
    drift = np.cumsum(rng.normal(0, 0.001, size=(len(idx), 3)), axis=0)
    scale = rng.choice([1.0, 1.0, 0.7])
    world = R.from_rotvec(rng.normal(0, 1.0, 3))
    est_pos = world.apply(scale * (pos[idx] + drift + rng.normal(0, 0.004, (len(idx), 3)))) + rng.normal(0, 2, 3)
    est_rot = world * rot[idx] * R.from_rotvec(rng.normal(0, 0.01, (len(idx), 3)))
    est_path = os.path.join(folder, f"est_{k}.txt")
    write_tum(est_path, t0 + est_t + offset, est_pos, est_rot.as_quat())
    return gt_path, est_path


# (name, gyslam args, evo evaluation)
def cases():
    out = []
    for align, flags in [("none", []), ("se3", ["-a"]), ("sim3", ["-a", "-s"]), ("scale", ["-s"])]:
        out.append((f"ape_trans_{align}", ["ape", *flags], ("ape", metrics.PoseRelation.translation_part, align, None)))
    out.append(("ape_angle_deg_se3", ["ape", "-a", "--relation", "angle_deg"], ("ape", metrics.PoseRelation.rotation_angle_deg, "se3", None)))
    for d, u in [(1, "f"), (7, "f"), (0.5, "m"), (2, "m")]:
        unit = metrics.Unit.frames if u == "f" else metrics.Unit.meters
        for rel, rname in [(metrics.PoseRelation.translation_part, "trans"), (metrics.PoseRelation.rotation_angle_deg, "angle_deg")]:
            out.append((f"rpe_{rname}_{d}{u}_se3", ["rpe", "-a", "--delta", str(d), "--delta-unit", u, "--relation", rname], ("rpe", rel, "se3", (d, unit))))
    out.append(("rpe_trans_1m_sim3", ["rpe", "-a", "-s", "--delta", "1", "--delta-unit", "m"], ("rpe", metrics.PoseRelation.translation_part, "sim3", (1, metrics.Unit.meters))))
    return out


def evo_eval(gt_path, est_path, spec, max_diff=0.01, offset=0.0):
    kind, relation, align, delta = spec
    ref = file_interface.read_tum_trajectory_file(gt_path)
    est = file_interface.read_tum_trajectory_file(est_path)
    ref, est = sync.associate_trajectories(ref, est, max_diff=max_diff, offset_2=offset)
    if align != "none":
        est.align(ref, correct_scale=(align == "sim3"), correct_only_scale=(align == "scale"))
    if kind == "ape":
        m = metrics.APE(relation)
    else:
        m = metrics.RPE(relation, delta[0], delta[1], all_pairs=False)
    m.process_data((ref, est))
    s = m.get_all_statistics()
    s["pairs"] = len(m.error)
    return s


def gyslam_eval(binary, gt_path, est_path, args):
    out = subprocess.run([binary, "eval", args[0], gt_path, est_path, *args[1:], "--json"], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"gyslam {args} failed: {out.stderr}")
    return json.loads(out.stdout)


def median_time(cmd, runs):
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=True)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gyslam", default="target/release/gyslam")
    ap.add_argument("--pairs", type=int, default=12)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--timing-ref", default="../shared/fixtures/eval/fr2_desk_groundtruth.txt")
    ap.add_argument("--timing-est", default="../shared/fixtures/eval/fr2_desk_ORB.txt")
    ap.add_argument("--out", default="bench/out")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    rng = np.random.default_rng(a.seed)
    worst = {"rel": 0.0}
    checked = 0
    with tempfile.TemporaryDirectory() as folder:
        for k in range(a.pairs):
            gt, est = make_pair(rng, folder, k)
            for name, args, spec in cases():
                try:
                    ev = evo_eval(gt, est, spec)
                except Exception as e:  # evo found no pairs for this delta: gyslam must refuse too
                    out = subprocess.run([a.gyslam, "eval", args[0], gt, est, *args[1:], "--json"], capture_output=True)
                    assert out.returncode == 2, f"pair {k} {name}: evo raised {e!r}, gyslam exit {out.returncode}"
                    continue
                ours = gyslam_eval(a.gyslam, gt, est, args)
                assert ours["pairs"] == ev["pairs"], f"pair {k} {name}: pairs {ours['pairs']} vs evo {ev['pairs']}"
                for s in STATS:
                    rel = abs(ours[s] - ev[s]) / max(abs(ev[s]), 1e-300)
                    if rel > worst["rel"]:
                        worst = {"rel": rel, "pair": k, "case": name, "stat": s, "gyslam": ours[s], "evo": ev[s]}
                checked += 1
        # Association options too.
        gt, est = make_pair(rng, folder, 99)
        for max_diff, offset in [(0.02, 0.0), (0.005, 0.003), (0.01, -0.01)]:
            ev = evo_eval(gt, est, ("ape", metrics.PoseRelation.translation_part, "se3", None), max_diff, offset)
            ours = gyslam_eval(a.gyslam, gt, est, ["ape", "-a", "--t-max-diff", str(max_diff), "--t-offset", str(offset)])
            assert ours["pairs"] == ev["pairs"], (max_diff, offset, ours["pairs"], ev["pairs"])
            for s in STATS:
                rel = abs(ours[s] - ev[s]) / max(abs(ev[s]), 1e-300)
                worst = max(worst, {"rel": rel, "case": f"sync {max_diff} {offset}", "stat": s}, key=lambda w: w["rel"])
            checked += 1

    timing = {}
    if os.path.isfile(a.timing_ref) and os.path.isfile(a.timing_est):
        for name, evo_cmd, ours_cmd in [
            ("ape -a", ["evo_ape", "tum", a.timing_ref, a.timing_est, "-a"], [a.gyslam, "eval", "ape", a.timing_ref, a.timing_est, "-a"]),
            ("rpe -a --delta 1 --delta-unit m", ["evo_rpe", "tum", a.timing_ref, a.timing_est, "-a", "--delta", "1", "--delta_unit", "m"], [a.gyslam, "eval", "rpe", a.timing_ref, a.timing_est, "-a", "--delta", "1", "--delta-unit", "m"]),
        ]:
            # Interleave the two tools so machine noise hits both alike.
            evo_t, ours_t = [], []
            for _ in range(a.runs):
                evo_t.append(median_time(evo_cmd, 1))
                ours_t.append(median_time(ours_cmd, 1))
            timing[name] = {"evo_s": statistics.median(evo_t), "gyslam_s": statistics.median(ours_t)}
            timing[name]["speedup"] = timing[name]["evo_s"] / timing[name]["gyslam_s"]

    report = {"evo_version": "1.38.1", "cases_checked": checked, "worst_relative_difference": worst, "timing_median_s": timing, "runs": a.runs}
    with open(os.path.join(a.out, "evo_compare.json"), "w") as f:
        json.dump(report, f, indent=2)
    print(json.dumps(report, indent=2))
    if timing:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(7, 3.5))
        names = list(timing)
        x = np.arange(len(names))
        ax.bar(x - 0.2, [timing[n]["evo_s"] * 1000 for n in names], 0.4, label="evo 1.38.1")
        ax.bar(x + 0.2, [timing[n]["gyslam_s"] * 1000 for n in names], 0.4, label="gyslam eval")
        ax.set_xticks(x, names)
        ax.set_ylabel(f"wall time per run, ms (median of {a.runs})")
        ax.set_title(f"TUM fr2/desk ORB-SLAM2 estimate; {checked} held-out cases agree to {worst['rel']:.1e}")
        for i, n in enumerate(names):
            ax.text(i + 0.2, timing[n]["gyslam_s"] * 1000, f"{timing[n]['speedup']:.0f}x", ha="center", va="bottom")
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(a.out, "evo_compare.png"), dpi=120)
    if worst["rel"] > 1e-6:
        sys.exit(f"disagreement above 1e-6: {worst}")


if __name__ == "__main__":
    main()
