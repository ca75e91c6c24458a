#!/usr/bin/env python3
"""The detector's input size: mAP on a val split and the time of one forward pass, by size.

For each weights file and each size S, `gyslam val --imgsz S --json` (val.py's thresholds, the
val split letterboxed to S on its longer side, rectangular batches) gives mAP@0.5 and
mAP@0.5:0.95; `gyslam bench detect --imgsz WxH --threads 1` times one forward pass on the input
the pipeline builds for a 640x480 frame at S (S x 3S/4 rounded up to the stride, 32). The
picture has both against S: a size that the SLAM pipeline can afford (the detection thread
shares 2 cores with ORB extraction and tracking, docs/BENCHMARKS.md) and what it buys.

Usage: python3 bench/map_by_imgsz.py --data DATA.yaml --weights A.safetensors[,B.safetensors]
       [--names A,B] [--sizes 320,352,384,416,480,512,640] [--gyslam target/release/gyslam]
       [--out bench/out/map_by_imgsz]
Writes OUT/map_by_imgsz.json and OUT/map_by_imgsz.png. Needs matplotlib.
"""
import argparse
import json
import math
import os
import re
import subprocess
import sys


def val(gyslam, data, weights, size):
    out = subprocess.run([gyslam, "val", "--data", data, "--weights", weights, "--imgsz", str(size), "--json"],
                         check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def forward_ms(gyslam, size, runs):
    """Median ms of one single-thread forward pass on a 640x480 frame's letterboxed input."""
    height = int(math.ceil(size * 480 / 640 / 32) * 32)
    out = subprocess.run([gyslam, "bench", "detect", "--imgsz", f"{size}x{height}", "--threads", "1",
                          "--runs", str(runs)], check=True, capture_output=True, text=True)
    m = re.search(r"median ([0-9.]+) ms", out.stdout + out.stderr)
    if not m:
        sys.exit(f"bench detect printed no median: {out.stdout}{out.stderr}")
    return float(m.group(1)), f"{size}x{height}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--weights", required=True, help="comma-separated weights files")
    ap.add_argument("--names", help="comma-separated labels for the weights (default: file names)")
    ap.add_argument("--sizes", default="320,352,384,416,480,512,640")
    ap.add_argument("--runs", type=int, default=10, help="timed forward passes per size")
    ap.add_argument("--gyslam", default="target/release/gyslam")
    ap.add_argument("--out", default="bench/out/map_by_imgsz")
    a = ap.parse_args()
    weights = a.weights.split(",")
    names = a.names.split(",") if a.names else [os.path.basename(w) for w in weights]
    if len(names) != len(weights):
        sys.exit("--names needs one label per weights file")
    sizes = [int(s) for s in a.sizes.split(",")]
    os.makedirs(a.out, exist_ok=True)

    times = {}
    for s in sizes:
        ms, shape = forward_ms(a.gyslam, s, a.runs)
        times[s] = {"input": shape, "forward_ms": ms}
        print(f"{shape}: {ms:.1f} ms a forward pass (1 thread)")
    scores = {}
    for w, name in zip(weights, names):
        rows = []
        for s in sizes:
            r = val(a.gyslam, a.data, w, s)
            rows.append({"imgsz": s, "map50": r["map50"], "map": r["map"],
                         "per_class_ap50": {c.get("name", str(c["class"])): c["ap50"] for c in r["per_class"]}})
            print(f"{name} at {s}: mAP@0.5 {r['map50']:.3f}, mAP@0.5:0.95 {r['map']:.3f}")
        scores[name] = rows
    json.dump({"data": a.data, "times": times, "scores": scores}, open(os.path.join(a.out, "map_by_imgsz.json"), "w"),
              indent=1)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name, rows in scores.items():
        left.plot([r["imgsz"] for r in rows], [r["map50"] for r in rows], "o-", label=f"{name} mAP@0.5")
        left.plot([r["imgsz"] for r in rows], [r["map"] for r in rows], "s--", label=f"{name} mAP@0.5:0.95")
    left.axhline(0.9, color="grey", lw=0.8, ls=":")
    left.set_xlabel("input size (longer side, px)")
    left.set_ylabel("mAP on the val split")
    left.set_title(os.path.basename(os.path.dirname(os.path.abspath(a.data))))
    left.grid(alpha=0.3)
    left.legend(fontsize=8)
    right.plot(sizes, [times[s]["forward_ms"] for s in sizes], "o-", color="k")
    for s in sizes:
        right.annotate(times[s]["input"], (s, times[s]["forward_ms"]), fontsize=7, xytext=(3, -10),
                       textcoords="offset points")
    right.set_xlabel("input size (longer side, px)")
    right.set_ylabel("ms, one forward pass, 1 thread")
    right.set_title("GY forward pass on a 640x480 frame's input")
    right.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "map_by_imgsz.png"), dpi=110)
    print(f"wrote {a.out}/map_by_imgsz.json and map_by_imgsz.png")


if __name__ == "__main__":
    main()
