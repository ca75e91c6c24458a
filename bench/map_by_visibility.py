#!/usr/bin/env python3
"""Where the detector's mAP goes, by occlusion and truncation: recall and mAP@0.5 by the visible share of objects.

Needs a dataset made with `gyslam sim detection-dataset ... --visibility`, whose
visibility/val/<stem>.txt gives, for each label line, the share of the object's unoccluded
silhouette in the image that is visible (occlusion) and the share of its projection that lies in
the image (truncation). Runs `gyslam detect` on the val images (conf 0.001, IoU 0.6, as val.py)
and reports:
- per class and bin of each share, how many labels there are and the share found by a detection
  of their class at IoU >= 0.5 and conf >= 0.25 (the detector's working threshold in SLAM);
- mAP@0.5 and mAP@0.5:0.95 from `gyslam eval map` when the labels under a visible share are
  ignored, COCO-style (as bench/map_by_object_size.py does with sizes), as KITTI's and
  CityPersons' occlusion levels split their benchmarks.
Writes OUT/map_by_visibility.json and OUT/recall_by_visibility.png.

Usage: python3 bench/map_by_visibility.py --data DATA.yaml [--gyslam target/release/gyslam] [--weights W] [--imgsz S]
       [--shares 0,0.1,0.25,0.5] [--out bench/out/map_by_visibility]
Needs numpy, pillow and matplotlib.
"""
import argparse
import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from map_by_object_size import iou, labels_of, map_ignoring, run_detect  # noqa: E402

BINS = [0.0, 0.1, 0.25, 0.5, 0.75, 1.0001]


def shares_of(path):
    """(occlusion share, in-frame share) per label line."""
    if not os.path.exists(path):
        return []
    return [(float(f[0]), float(f[3])) for f in (line.split() for line in open(path)) if f]


def bin_of(s):
    return next(j for j in range(len(BINS) - 1) if s < BINS[j + 1])


def table(title, names, counts, found, bins):
    print(f"{title:>13}  " + "  ".join(f"{b:>11}" for b in bins))
    for c in range(len(names)):
        cells = [f"{found[c][j]:4d}/{counts[c][j]:<4d}" + (f"{found[c][j] / counts[c][j]:.2f}" if counts[c][j] else "   -")
                 for j in range(len(bins))]
        print(f"{names[c]:>13}  " + "  ".join(f"{x:>11}" for x in cells))


def bars(ax, names, counts, found, bins, xlabel):
    width = 0.27
    for c in range(len(names)):
        xs = [j + (c - 1) * width for j in range(len(bins))]
        rec = [found[c][j] / counts[c][j] if counts[c][j] else 0 for j in range(len(bins))]
        ax.bar(xs, rec, width, label=names[c])
        for x, r, n in zip(xs, rec, counts[c]):
            ax.text(x, r + 0.01, str(n), ha="center", fontsize=6)
    ax.set_xticks(range(len(bins)), bins, fontsize=7)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylim(0, 1.1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="data.yaml of a dataset made with --visibility (its val split is used)")
    ap.add_argument("--gyslam", default="target/release/gyslam")
    ap.add_argument("--weights", help="weights to score (default: the shipped model)")
    ap.add_argument("--imgsz", type=int, help="input size (default: the weights' training size)")
    ap.add_argument("--shares", default="0,0.1,0.25,0.5", help="visible-share limits for the mAP rows")
    ap.add_argument("--out", default="bench/out/map_by_visibility")
    args = ap.parse_args()
    root = os.path.dirname(os.path.abspath(args.data))
    images, labels, vis = (os.path.join(root, d, "val") for d in ("images", "labels", "visibility"))
    if not os.path.isdir(vis):
        sys.exit(f"{args.data}: no visibility/val beside it (make the dataset with --visibility)")
    os.makedirs(args.out, exist_ok=True)
    preds = run_detect(args.gyslam, images, args.weights, args.imgsz)
    share = {}
    names = ["person", "robot", "package"]
    counts = {kind: {c: [0] * (len(BINS) - 1) for c in range(3)} for kind in ("occ", "trunc")}
    found = {kind: {c: [0] * (len(BINS) - 1) for c in range(3)} for kind in ("occ", "trunc")}
    for p in preds:
        stem = os.path.splitext(os.path.basename(p["image"]))[0]
        gt = labels_of(os.path.join(labels, stem + ".txt"), p["width"], p["height"])
        sh = shares_of(os.path.join(vis, stem + ".txt"))
        if len(sh) != len(gt):
            sys.exit(f"{vis}/{stem}.txt: {len(sh)} lines for {len(gt)} labels")
        for k, ((c, b), (occ, in_frame)) in enumerate(zip(gt, sh)):
            share[(stem, k)] = occ
            hit = any(d["class"] == c and d["score"] >= 0.25 and iou(b, d["bbox"]) >= 0.5 for d in p["detections"])
            for kind, s in (("occ", occ), ("trunc", in_frame)):
                counts[kind][c][bin_of(s)] += 1
                found[kind][c][bin_of(s)] += int(hit)
    bins = [f"{BINS[j]:.2f}-{min(BINS[j + 1], 1.0):.2f}" for j in range(len(BINS) - 1)]
    table("visible share", names, counts["occ"], found["occ"], bins)
    table("in the image", names, counts["trunc"], found["trunc"], bins)
    rows = []
    for limit in [float(s) for s in args.shares.split(",")]:
        m, kept_n, ignored_n = map_ignoring(
            args.gyslam, args.data, preds, labels, os.path.join(args.out, f"share{limit:.2f}"),
            lambda stem, k, c, b: share[(stem, k)] >= limit)
        rows.append({"min_share": limit, "labels": kept_n, "ignored": ignored_n, "map50": m["map50"], "map": m["map"],
                     "per_class": [{k: c[k] for k in ("name", "ap50", "r")} for c in m["per_class"]]})
        per = ", ".join(f"{c['name']} {c['ap50']:.3f} (R {c['r']:.2f})" for c in m["per_class"])
        print(f"share >= {limit:.2f}: {kept_n:5d} kept, {ignored_n:4d} ignored, mAP@0.5 {m['map50']:.3f}, "
              f"mAP@0.5:0.95 {m['map']:.3f}; {per}")
    json.dump({"bins": bins, "labels": counts, "found": found, "map_rows": rows},
              open(os.path.join(args.out, "map_by_visibility.json"), "w"), indent=1)

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), dpi=110, sharey=True)
    bars(axes[0], names, counts["occ"], found["occ"], bins, "visible share of the unoccluded silhouette (numbers: labels)")
    bars(axes[1], names, counts["trunc"], found["trunc"], bins, "share of the projection inside the image")
    axes[0].set_ylabel("found (IoU 0.5, conf 0.25)")
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle(f"recall by occlusion and truncation, {os.path.basename(root)} val", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "recall_by_visibility.png"))
    print(f"picture: {args.out}/recall_by_visibility.png")


if __name__ == "__main__":
    main()
