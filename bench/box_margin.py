#!/usr/bin/env python3
"""How much a few pixels of box edge cost SLAM: the simulator's exact boxes, grown or shrunk.

Every dynamic box of a simulated sequence's labels/ (the exact boxes of the visible pixels) is
grown by G pixels on each side (negative G shrinks it), written into a copy of the sequence
(the images linked, not copied), and `gyslam run --detector labels --dynamic-filter MODE
--sequential --no-dense` tracks it in each mode; `gyslam eval ape -a` scores the trajectory and
stats.json's `inliers_on_moving` says how many tracking inliers lay on people. A detector's
boxes are off by about this much (IoU 0.86-0.93 against the labels on seated people), so the
table is what a detector's box errors can cost, with the detector itself out of the picture.

Usage: python3 bench/box_margin.py --sequences SEQ_DIR[,SEQ_DIR...] [--grow -8,-4,0,4,8,16]
       [--modes box,box-depth] [--gyslam target/release/gyslam] [--out bench/out/box_margin]
Writes OUT/box_margin.md, OUT/box_margin.json and OUT/box_margin.png (matplotlib); the grown
sequences and the runs go under OUT/work/.
"""
import argparse
import json
import math
import os
import subprocess
import sys


def grown_labels(src, dst, grow, width, height):
    """Copy labels/ from `src` to `dst` with every box grown by `grow` pixels a side, clipped
    to the image; a box shrunk to nothing is dropped."""
    os.makedirs(dst, exist_ok=True)
    for name in os.listdir(src):
        lines = []
        with open(os.path.join(src, name)) as f:
            for line in f:
                p = line.split()
                if not p:
                    continue
                c, cx, cy, w, h = int(p[0]), *map(float, p[1:5])
                gx, gy = grow / width, grow / height
                x0, y0 = max(0.0, cx - w / 2 - gx), max(0.0, cy - h / 2 - gy)
                x1, y1 = min(1.0, cx + w / 2 + gx), min(1.0, cy + h / 2 + gy)
                if x1 > x0 and y1 > y0:
                    lines.append(f"{c} {(x0 + x1) / 2:.6f} {(y0 + y1) / 2:.6f} {x1 - x0:.6f} {y1 - y0:.6f}")
        with open(os.path.join(dst, name), "w") as f:
            f.write("\n".join(lines) + ("\n" if lines else ""))


def image_size(sequence):
    """Width and height from the sequence's settings.yaml (Camera.width / Camera.height)."""
    size = {}
    with open(os.path.join(sequence, "settings.yaml")) as f:
        for line in f:
            key, _, value = line.partition(":")
            if key.strip() in ("Camera.width", "Camera.height"):
                size[key.strip()] = int(float(value.split("#")[0]))
    if len(size) != 2:
        sys.exit(f"{sequence}/settings.yaml: no Camera.width and Camera.height")
    return size["Camera.width"], size["Camera.height"]


def run(cmd):
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    return out.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sequences", required=True, help="comma-separated simulated sequence folders")
    ap.add_argument("--grow", default="-8,-4,0,4,8,16", help="pixels a side, comma-separated (0 is the reference)")
    ap.add_argument("--modes", default="box,box-depth")
    ap.add_argument("--gyslam", default="target/release/gyslam")
    ap.add_argument("--out", default="bench/out/box_margin")
    a = ap.parse_args()
    sequences = a.sequences.split(",")
    grows = [int(g) for g in a.grow.split(",")]
    modes = a.modes.split(",")
    if 0 not in grows:
        sys.exit("--grow must include 0, the exact boxes every other margin is compared with")
    for s in sequences:
        for need in ("labels", "groundtruth.txt", "settings.yaml", "instances.txt"):
            if not os.path.exists(os.path.join(s, need)):
                sys.exit(f"{s}: no {need} (a sequence `gyslam sim` made is needed)")
    work = os.path.join(a.out, "work")
    os.makedirs(work, exist_ok=True)

    results = {}
    for s in sequences:
        name = os.path.basename(os.path.normpath(s))
        width, height = image_size(s)
        for g in grows:
            copy = os.path.join(work, f"{name}_grow{g}")
            if not os.path.isdir(copy):
                os.makedirs(copy)
                for entry in os.listdir(s):
                    if entry != "labels":
                        os.symlink(os.path.abspath(os.path.join(s, entry)), os.path.join(copy, entry))
                grown_labels(os.path.join(s, "labels"), os.path.join(copy, "labels"), g, width, height)
            for mode in modes:
                out = os.path.join(work, f"{name}_grow{g}_{mode}")
                run([a.gyslam, "run", "--sequence", copy, "--detector", "labels", "--dynamic-filter", mode,
                     "--sequential", "--no-dense", "--out", out])
                ape = json.loads(run([a.gyslam, "eval", "ape", os.path.join(s, "groundtruth.txt"),
                                      os.path.join(out, "trajectory.txt"), "-a", "--json"]))
                with open(os.path.join(out, "stats.json")) as f:
                    moving = json.load(f)["inliers_on_moving"]
                results[(name, g, mode)] = {"ate_mm": ape["rmse"] * 1e3, "on_moving": moving["on_moving"],
                                            "at_moving_rim": moving.get("at_moving_rim")}
                print(f"{name} grow {g:+d} px {mode}: ATE {ape['rmse'] * 1e3:.2f} mm, "
                      f"{moving['on_moving']} inliers on people", flush=True)

    names = [os.path.basename(os.path.normpath(s)) for s in sequences]
    lines = ["# Exact boxes grown and shrunk", "",
             f"`python3 bench/box_margin.py --sequences {a.sequences} --grow {a.grow} --modes {a.modes}`", "",
             "ATE RMSE in mm, one sequential run each, " + " / ".join(modes) + ":", "",
             "| sequence | " + " | ".join(f"{g:+d} px" for g in grows) + " |", "|---|" + "---|" * len(grows)]
    for n in names:
        cells = [" / ".join(f"{results[(n, g, m)]['ate_mm']:.2f}" for m in modes) for g in grows]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    summary = {}
    for m in modes:
        cells = []
        for g in grows:
            ratios = [results[(n, g, m)]["ate_mm"] / results[(n, 0, m)]["ate_mm"] for n in names]
            gm = math.exp(sum(math.log(r) for r in ratios) / len(ratios))
            summary[(m, g)] = gm
            cells.append(f"{gm:.2f} ({sum(r < 1 for r in ratios)}/{len(ratios)})")
        lines.append(f"| {m}: against 0 px, geometric mean (lower on) | " + " | ".join(cells) + " |")
    for m in modes:
        cells = [str(sum(results[(n, g, m)]["on_moving"] for n in names)) for g in grows]
        lines.append(f"| {m}: inliers on people, all sequences | " + " | ".join(cells) + " |")
    with open(os.path.join(a.out, "box_margin.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(a.out, "box_margin.json"), "w") as f:
        json.dump([{"sequence": n, "grow_px": g, "mode": m, **v} for (n, g, m), v in results.items()], f, indent=1)
    print("\n".join(lines))

    plot(a.out, names, grows, modes, results, summary)


def plot(out, names, grows, modes, results, summary):
    """Each sequence's ATE against its exact boxes' (thin), and the geometric mean (thick)."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is missing: no box_margin.png (pip install matplotlib)", file=sys.stderr)
        return
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for i, m in enumerate(modes):
        for n in names:
            ax.plot(grows, [results[(n, g, m)]["ate_mm"] / results[(n, 0, m)]["ate_mm"] for g in grows],
                    color=f"C{i}", alpha=0.25, lw=1)
        ax.plot(grows, [summary[(m, g)] for g in grows], color=f"C{i}", lw=2.5, marker="o",
                label=f"{m} (geometric mean of {len(names)})")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel("box grown by (px a side; negative: shrunk)")
    ax.set_ylabel("ATE RMSE / ATE with the exact boxes")
    ax.set_title("The simulator's exact boxes, grown and shrunk", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "box_margin.png"), dpi=110)


if __name__ == "__main__":
    main()
