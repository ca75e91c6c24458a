#!/usr/bin/env python3
"""The floor under a dynamic sequence's ATE: the same sequence without its people.

A simulated sequence's ground truth names the `gyslam sim` command that made it. Run again
with `--agents none`, that command gives its empty twin: the same room, textures, camera path
and frame times, with nobody in it. Plain SLAM on the twin is what the tracker reaches when
nothing moves, so it bounds what any dynamic filter can reach on the original (a filter can
only remove the people's harm, not the scene's own difficulty). This script makes the twin,
runs `gyslam run --sequential --no-dense` (bit-reproducible) on it with `--detector none` and
on the original with each requested mode, and plots each run's per-frame position error
(APE, `gyslam eval ape`, SE(3) alignment or, where the ground truth leaves it degenerate, the
first poses aligned) over time.

Usage: python3 bench/empty_twin.py --sequence SUITE/SEQ [--modes none,box,box-depth]
       [--detector gy] [--align auto|se3|origin] [--gyslam target/release/gyslam]
       [--out bench/out/empty_twin]
Writes OUT/<seq>_empty (the twin), OUT/runs/..., OUT/empty_twin.json and OUT/empty_twin.png.
Needs matplotlib.
"""
import argparse
import json
import os
import re
import shlex
import subprocess
import sys


def sim_command(sequence):
    """The `gyslam sim` arguments recorded in the sequence's ground-truth header."""
    with open(os.path.join(sequence, "groundtruth.txt")) as f:
        for line in f:
            if not line.startswith("#"):
                break
            m = re.match(r"# file: '(gyslam sim .*)'", line.strip())
            if m:
                return shlex.split(m.group(1))[2:]
    sys.exit(f"{sequence}/groundtruth.txt: no \"# file: 'gyslam sim ...'\" line (not a simulated sequence?)")


def possible_values(gyslam):
    """`gyslam sim --help`'s value names per option, e.g. {"--camera": ["xyz", "rpy", ...]}."""
    text = subprocess.run([gyslam, "sim", "--help"], check=True, capture_output=True, text=True).stdout
    return {m.group(1): [v.strip() for v in m.group(2).split(",")]
            for m in re.finditer(r"(--[a-z-]+) <[A-Z]+>.*?\[possible values: ([^\]]+)\]", text)}


def twin_args(args, values):
    """The same arguments with the agents replaced by none. The header prints the enums' Rust
    names (PlantFactory, HalfSphere); each is matched to its CLI value ignoring case and hyphens."""
    out, i = [], 0
    while i < len(args):
        a = args[i]
        if a in values and i + 1 < len(args):
            value = "none" if a == "--agents" else args[i + 1]
            key = value.replace("-", "").lower()
            match = [v for v in values[a] if v.replace("-", "").lower() == key]
            if not match:
                sys.exit(f"{a} {value}: not one of {values[a]}")
            out += [a, match[0]]
            i += 2
        else:
            out.append(a)
            i += 1
    if "--agents" not in out:
        out += ["--agents", "none"]
    return out


def load_tum(path):
    rows = []
    with open(path) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            v = [float(x) for x in line.split()]
            rows.append((v[0], v[1:4]))
    return rows


def eval_ape(gyslam, gt, est, align, tmp):
    """`gyslam eval ape` with the alignment asked for; "auto" is SE(3), or the first poses
    where the ground truth leaves SE(3) degenerate (as `gyslam bench slam` chooses). Returns the
    alignment used and the JSON summary; the aligned trajectory goes to `tmp`."""
    for choice in (["se3", "origin"] if align == "auto" else [align]):
        flag = ["--align-origin"] if choice == "origin" else ["-a"]
        out = subprocess.run([gyslam, "eval", "ape", gt, est, *flag, "--json", "--save-aligned", tmp],
                             capture_output=True, text=True)
        if out.returncode == 0:
            return choice, json.loads(out.stdout)
        if align != "auto" or "degenerate" not in out.stderr:
            break
    sys.exit(f"gyslam eval ape {gt} {est}: {out.stderr.strip()}")


def per_frame_error(gyslam, gt, est, align, tmp):
    """Per-frame position error (m) after the alignment `gyslam eval ape` makes, against the
    ground-truth pose nearest in time (evo's association, max difference 0.01 s). Returns the
    alignment used (see `eval_ape`), the summary and the errors."""
    align, summary = eval_ape(gyslam, gt, est, align, tmp)
    ref = load_tum(gt)
    stamps = [t for t, _ in ref]
    errors = []
    j = 0
    for t, p in load_tum(tmp):
        while j + 1 < len(stamps) and abs(stamps[j + 1] - t) <= abs(stamps[j] - t):
            j += 1
        if abs(stamps[j] - t) > 0.01:
            continue
        q = ref[j][1]
        errors.append((t, sum((a - b) ** 2 for a, b in zip(p, q)) ** 0.5))
    return align, summary, errors


def run(gyslam, sequence, detector, mode, out):
    cmd = [gyslam, "run", "--sequence", sequence, "--detector", detector, "--no-dense", "--sequential",
           "--out", out]
    if mode != "none":
        cmd += ["--dynamic-filter", mode]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    with open(os.path.join(out, "stats.json")) as f:
        return json.load(f)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sequence", required=True, help="a simulated sequence (TUM layout)")
    ap.add_argument("--modes", default="none,box,box-depth")
    ap.add_argument("--detector", default="gy", help="for the box modes: gy, gy:WEIGHTS or labels")
    ap.add_argument("--align", default="auto", choices=["auto", "se3", "origin"],
                    help="auto: SE(3), or the first poses where SE(3) is degenerate")
    ap.add_argument("--gyslam", default="target/release/gyslam")
    ap.add_argument("--out", default="bench/out/empty_twin")
    a = ap.parse_args()
    seq = a.sequence.rstrip("/")
    name = os.path.basename(seq)
    args = sim_command(seq)
    align = a.align
    os.makedirs(os.path.join(a.out, "runs"), exist_ok=True)

    twin = os.path.join(a.out, f"{name}_empty")
    if not os.path.exists(os.path.join(twin, "groundtruth.txt")):
        subprocess.run([a.gyslam, "sim", *twin_args(args, possible_values(a.gyslam)), "--out", twin], check=True, capture_output=True)
    # The twin is tracked with the original's settings (same camera, same feature budget).
    settings = os.path.join(seq, "settings.yaml")
    if os.path.exists(settings):
        with open(settings) as src, open(os.path.join(twin, "settings.yaml"), "w") as dst:
            dst.write(src.read())
    gt = os.path.join(seq, "groundtruth.txt")
    twin_gt = os.path.join(twin, "groundtruth.txt")
    if [t for t, _ in load_tum(gt)] != [t for t, _ in load_tum(twin_gt)]:
        sys.exit(f"{twin_gt}: the twin's ground-truth stamps differ from {gt}")

    cases = [(f"{name}_empty", twin, "none", "none")]
    cases += [(name, seq, "none" if m == "none" else a.detector, m) for m in a.modes.split(",")]
    results = []
    for label, path, detector, mode in cases:
        out = os.path.join(a.out, "runs", f"{label}_{mode}")
        stats = run(a.gyslam, path, detector, mode, out)
        # The first run settles "auto"; the others use its choice, so they compare.
        align, summary, errors = per_frame_error(a.gyslam, twin_gt if path == twin else gt,
                                                 os.path.join(out, "trajectory.txt"), align,
                                                 os.path.join(out, "aligned.txt"))
        results.append({"sequence": label, "mode": mode, "detector": detector, "ate_rmse_mm": summary["rmse"] * 1e3,
                        "tracked": stats["tracked"], "frames": stats["frames"], "keyframes": stats["keyframes"],
                        "map_points": stats["map_points"], "errors": errors})
        print(f"{label:32s} {mode:10s} ATE RMSE {summary['rmse'] * 1e3:7.2f} mm, "
              f"{stats['tracked']}/{stats['frames']} tracked, {stats['keyframes']} keyframes")
    floor = results[0]["ate_rmse_mm"]
    with open(os.path.join(a.out, "empty_twin.json"), "w") as f:
        json.dump({"sequence": seq, "twin": twin, "alignment": align, "floor_mm": floor,
                   "runs": [{k: v for k, v in r.items() if k != "errors"} for r in results]}, f, indent=1)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for r in results:
        t0 = r["errors"][0][0] if r["errors"] else 0.0
        xs = [t - t0 for t, _ in r["errors"]]
        ys = [e * 1e3 for _, e in r["errors"]]
        style = "k--" if r["sequence"].endswith("_empty") else "-"
        label = ("empty twin, plain SLAM" if r["sequence"].endswith("_empty") else
                 f"{r['mode']}" + ("" if r["mode"] == "none" else f" ({r['detector']})"))
        ax.plot(xs, ys, style, lw=1.2, label=f"{label}: ATE RMSE {r['ate_rmse_mm']:.2f} mm")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position error (mm)")
    ax.set_yscale("log")
    ax.set_title(f"{name}: per-frame APE ({'first poses aligned' if align == 'origin' else 'SE(3) alignment'}), "
                 "sequential runs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "empty_twin.png"), dpi=110)
    print(f"wrote {a.out}/empty_twin.json and empty_twin.png (floor {floor:.2f} mm)")


if __name__ == "__main__":
    main()
