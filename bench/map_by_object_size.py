#!/usr/bin/env python3
"""Where the detector's mAP goes: mAP@0.5 when labels below a size are ignored.

Runs `gyslam detect` on a dataset's val images (conf 0.001, IoU 0.6, as val.py), then scores the
detections with `gyslam eval map` several times: once against every label, then with the labels
whose shorter side is under S pixels (in the dataset's images) ignored, COCO-style: such a label
is dropped, and so is every detection of its class that overlaps it at IoU >= 0.5 without
overlapping a kept label of its class at IoU >= 0.5 (a detection of an ignored object is neither
right nor wrong). The rows say how much of the gap to a perfect detector is in small objects,
which a 320-px input barely resolves, and how much in the rest. It also writes a picture of the
missed large persons (red: the label, green: person detections at conf >= 0.25, blue: others).

Usage: python3 bench/map_by_object_size.py --data DATA.yaml [--gyslam target/release/gyslam] [--weights W] [--imgsz S]
       [--sizes 0,8,16,24,32,48] [--out bench/out/map_by_size]
Writes OUT/map_by_size.json and OUT/missed_persons.png. Needs numpy and pillow.
"""
import argparse
import json
import os
import subprocess
import sys

import numpy as np
from PIL import Image, ImageDraw


def iou(a, b):
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[2], b[2]), min(a[3], b[3])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / (union + 1e-9)


def labels_of(path, width, height):
    out = []
    if os.path.exists(path):
        for line in open(path):
            f = line.split()
            if len(f) < 5:
                continue
            c, cx, cy, w, h = int(f[0]), *map(float, f[1:5])
            out.append((c, [(cx - w / 2) * width, (cy - h / 2) * height, (cx + w / 2) * width, (cy + h / 2) * height]))
    return out


def yolo_line(c, b, width, height, conf=None):
    s = f"{c} {(b[0] + b[2]) / 2 / width:.6f} {(b[1] + b[3]) / 2 / height:.6f} {(b[2] - b[0]) / width:.6f} {(b[3] - b[1]) / height:.6f}"
    return s + (f" {conf:.6f}" if conf is not None else "") + "\n"


def run_detect(gyslam, images, weights=None, imgsz=None):
    """`gyslam detect` on a folder at val.py's thresholds: its JSON (one entry per image). The
    shipped model at its training size unless `weights` or `imgsz` say otherwise."""
    cmd = [gyslam, "detect", "--source", images, "--conf", "0.001", "--iou", "0.6", "--json"]
    if weights:
        cmd += ["--weights", weights]
    if imgsz:
        cmd += ["--imgsz", str(imgsz)]
    detect = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(detect.stdout)


def map_ignoring(gyslam, data, preds, labels, out, keep):
    """mAP of `preds` against the labels in `labels` for which `keep(stem, line, class, box)` holds,
    the others ignored COCO-style: such a label is dropped, and so is every detection of its class
    that overlaps it at IoU >= 0.5 without overlapping a kept label of its class at IoU >= 0.5.
    Writes the filtered labels and predictions under `out`; returns (eval map's JSON, kept, ignored)."""
    gt_dir, pred_dir = os.path.join(out, "labels"), os.path.join(out, "pred")
    os.makedirs(gt_dir, exist_ok=True)
    os.makedirs(pred_dir, exist_ok=True)
    kept_n = ignored_n = 0
    for p in preds:
        stem = os.path.splitext(os.path.basename(p["image"]))[0]
        w, h = p["width"], p["height"]
        kept, ignored = [], []
        for k, (c, b) in enumerate(labels_of(os.path.join(labels, stem + ".txt"), w, h)):
            (kept if keep(stem, k, c, b) else ignored).append((c, b))
        kept_n += len(kept)
        ignored_n += len(ignored)
        with open(os.path.join(gt_dir, stem + ".txt"), "w") as f:
            f.writelines(yolo_line(c, b, w, h) for c, b in kept)
        with open(os.path.join(pred_dir, stem + ".txt"), "w") as f:
            for d in p["detections"]:
                c, b = d["class"], d["bbox"]
                on_ignored = max((iou(b, g) for cc, g in ignored if cc == c), default=0.0)
                on_kept = max((iou(b, g) for cc, g in kept if cc == c), default=0.0)
                if on_ignored >= 0.5 and on_kept < 0.5:
                    continue
                f.write(yolo_line(c, b, w, h, d["score"]))
    m = json.loads(subprocess.run(
        [gyslam, "eval", "map", "--labels", gt_dir, "--pred", pred_dir, "--names", data, "--json"],
        check=True, capture_output=True, text=True).stdout)
    return m, kept_n, ignored_n


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="data.yaml of a YOLO dataset (its val split is used)")
    ap.add_argument("--gyslam", default="target/release/gyslam")
    ap.add_argument("--weights", help="weights to score (default: the shipped model)")
    ap.add_argument("--imgsz", type=int, help="input size (default: the weights' training size)")
    ap.add_argument("--sizes", default="0,8,16,24,32,48", help="shorter-side limits in pixels")
    ap.add_argument("--out", default="bench/out/map_by_size")
    args = ap.parse_args()
    root = os.path.dirname(os.path.abspath(args.data))
    images = os.path.join(root, "images", "val")
    labels = os.path.join(root, "labels", "val")
    if not os.path.isdir(images) or not os.path.isdir(labels):
        sys.exit(f"{args.data}: expected images/val and labels/val beside it")
    os.makedirs(args.out, exist_ok=True)
    preds = run_detect(args.gyslam, images, args.weights, args.imgsz)
    rows = []
    for size in [int(s) for s in args.sizes.split(",")]:
        m, kept_n, ignored_n = map_ignoring(
            args.gyslam, args.data, preds, labels, os.path.join(args.out, f"min{size}"),
            lambda stem, k, c, b: min(b[2] - b[0], b[3] - b[1]) >= size)
        rows.append({"min_side_px": size, "labels": kept_n, "ignored": ignored_n, "map50": m["map50"], "map": m["map"],
                     "per_class": [{k: c[k] for k in ("name", "ap50", "r")} for c in m["per_class"]]})
        per = ", ".join(f"{c['name']} {c['ap50']:.3f} (R {c['r']:.2f})" for c in m["per_class"])
        print(f"labels >= {size:3d} px: {kept_n:5d} kept, {ignored_n:4d} ignored, mAP@0.5 {m['map50']:.3f}, "
              f"mAP@0.5:0.95 {m['map']:.3f}; {per}")
    json.dump(rows, open(os.path.join(args.out, "map_by_size.json"), "w"), indent=1)

    # The persons a 320-px input resolves (shorter side >= 48 px) that no person detection at
    # conf >= 0.25 finds at IoU >= 0.5: the first twelve, drawn.
    missed = []
    for p in preds:
        stem = os.path.splitext(os.path.basename(p["image"]))[0]
        for c, b in labels_of(os.path.join(labels, stem + ".txt"), p["width"], p["height"]):
            if c != 0 or min(b[2] - b[0], b[3] - b[1]) < 48:
                continue
            best = max((iou(b, d["bbox"]) for d in p["detections"] if d["class"] == 0 and d["score"] >= 0.25), default=0)
            if best < 0.5:
                missed.append((p, b))
    tiles = []
    for p, b in missed[:12]:
        im = Image.open(p["image"]).convert("RGB")
        draw = ImageDraw.Draw(im)
        for d in p["detections"]:
            if d["score"] >= 0.25:
                draw.rectangle(d["bbox"], outline=(0, 200, 0) if d["class"] == 0 else (0, 0, 255), width=2)
        draw.rectangle(b, outline=(255, 0, 0), width=3)
        tiles.append(im.resize((240, 180)))
    if tiles:
        sheet = Image.new("RGB", (240 * 4, 180 * ((len(tiles) + 3) // 4)), "white")
        for k, t in enumerate(tiles):
            sheet.paste(t, ((k % 4) * 240, (k // 4) * 180))
        sheet.quantize(128).save(os.path.join(args.out, "missed_persons.png"), optimize=True)
    print(f"missed persons of >= 48 px: {len(missed)}; picture: {args.out}/missed_persons.png")


if __name__ == "__main__":
    main()
