#!/usr/bin/env python3
"""Boxes from a COCO-trained YOLOX ONNX model, written for `gyslam run --detector labels`.

The shipped GY weights (models/gy-sim.safetensors) are trained on the simulator's images only
and do not transfer to real cameras (README, "Real images"). `--detector labels` takes any
detector's boxes from SEQ/labels/<rgb stem>.txt (YOLO format `class cx cy w h conf`,
normalised); this script makes them with a YOLOX model exported to ONNX by YOLOX's
`tools/export_onnx.py` (input 1x3xSxS, BGR 0..255, letterboxed top-left with grey 114; output
[1, N, 5 + classes] with raw box terms on strides 8/16/32 and sigmoid objectness and class
scores: YOLOX's `decode_in_inference=False`), on CPU through onnxruntime.

Classes keep their COCO ids; by default only persons (0) are written, so the settings'
`Detector.DynamicClasses` should be `[0]` (COCO's class 1 is bicycle, not the simulator's robot).

Usage: python3 scripts/yolox_labels.py --model yolox_nano.onnx --sequence SEQ
       [--classes 0] [--conf 0.25] [--iou 0.45] [--out SEQ/labels] [--limit N]
Then:  gyslam run --sequence SEQ --detector labels --settings SETTINGS.yaml --out RUN
Needs onnxruntime, numpy and Pillow (pip install onnxruntime numpy pillow).
"""
import argparse
import os
import sys

import numpy as np
from PIL import Image


def letterbox(rgb, size):
    """YOLOX's ValTransform: scale to fit, top-left, grey 114, BGR, CHW float32."""
    h, w = rgb.shape[:2]
    r = min(size / h, size / w)
    nh, nw = int(h * r), int(w * r)
    resized = np.asarray(Image.fromarray(rgb).resize((nw, nh), Image.BILINEAR), dtype=np.float32)
    canvas = np.full((size, size, 3), 114.0, dtype=np.float32)
    canvas[:nh, :nw] = resized[:, :, ::-1]
    return canvas.transpose(2, 0, 1)[None], r


def decode(out, size, strides=(8, 16, 32)):
    """Raw box terms to pixel boxes (cx, cy, w, h) on the letterboxed input."""
    grids, scales = [], []
    for s in strides:
        n = size // s
        ys, xs = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        grids.append(np.stack([xs, ys], -1).reshape(-1, 2))
        scales.append(np.full((n * n, 1), s))
    grid, scale = np.concatenate(grids), np.concatenate(scales)
    if grid.shape[0] != out.shape[0]:
        sys.exit(f"the model gives {out.shape[0]} predictions; strides 8/16/32 at {size} px give {grid.shape[0]}")
    boxes = out.copy()
    boxes[:, :2] = (out[:, :2] + grid) * scale
    boxes[:, 2:4] = np.exp(out[:, 2:4]) * scale
    return boxes


def area(b):
    return (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])


def nms(xyxy, scores, iou):
    order = scores.argsort()[::-1]
    keep = []
    while order.size:
        i = order[0]
        keep.append(i)
        xx1 = np.maximum(xyxy[i, 0], xyxy[order[1:], 0])
        yy1 = np.maximum(xyxy[i, 1], xyxy[order[1:], 1])
        xx2 = np.minimum(xyxy[i, 2], xyxy[order[1:], 2])
        yy2 = np.minimum(xyxy[i, 3], xyxy[order[1:], 3])
        inter = np.clip(xx2 - xx1, 0, None) * np.clip(yy2 - yy1, 0, None)
        union = area(xyxy[i]) + area(xyxy[order[1:]]) - inter
        order = order[1:][inter / np.maximum(union, 1e-9) <= iou]
    return keep


def detect(session, rgb, size, classes, conf, iou):
    """(class, cx, cy, w, h, conf) rows, normalised to the image, class-wise NMS."""
    h, w = rgb.shape[:2]
    x, r = letterbox(rgb, size)
    out = session.run(None, {session.get_inputs()[0].name: x})[0][0]
    boxes = decode(out, size)
    cls_scores = boxes[:, 5:] * boxes[:, 4:5]
    rows = []
    for c in classes:
        score = cls_scores[:, c]
        sel = score >= conf
        if not sel.any():
            continue
        b, s = boxes[sel, :4] / r, score[sel]
        xyxy = np.stack([b[:, 0] - b[:, 2] / 2, b[:, 1] - b[:, 3] / 2, b[:, 0] + b[:, 2] / 2, b[:, 1] + b[:, 3] / 2], 1)
        xyxy[:, [0, 2]] = xyxy[:, [0, 2]].clip(0, w)
        xyxy[:, [1, 3]] = xyxy[:, [1, 3]].clip(0, h)
        for i in nms(xyxy, s, iou):
            x1, y1, x2, y2 = xyxy[i]
            if x2 - x1 < 1 or y2 - y1 < 1:
                continue
            rows.append((c, (x1 + x2) / 2 / w, (y1 + y2) / 2 / h, (x2 - x1) / w, (y2 - y1) / h, float(s[i])))
    return rows


def rgb_list(sequence):
    """The sequence's colour images in rgb.txt order (TUM layout)."""
    path = os.path.join(sequence, "rgb.txt")
    if not os.path.exists(path):
        sys.exit(f"{path}: not found (a TUM RGB-D folder has rgb.txt)")
    images = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            if line.startswith("#") or not line.strip():
                continue
            parts = line.split()
            if len(parts) < 2:
                sys.exit(f"{path}:{n}: expected 'timestamp filename'")
            images.append(os.path.join(sequence, parts[1]))
    return images


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, help="YOLOX ONNX file (raw outputs, decode_in_inference=False)")
    ap.add_argument("--sequence", help="TUM-layout folder: labels for every image of rgb.txt")
    ap.add_argument("--image", action="append", default=[], help="single images instead (repeatable)")
    ap.add_argument("--classes", default="0", help="comma-separated COCO class ids to keep (0 = person)")
    ap.add_argument("--conf", type=float, default=0.25)
    ap.add_argument("--iou", type=float, default=0.45)
    ap.add_argument("--out", help="labels folder (default SEQ/labels)")
    ap.add_argument("--limit", type=int, help="only the first N images")
    a = ap.parse_args()
    import onnxruntime as ort

    session = ort.InferenceSession(a.model, providers=["CPUExecutionProvider"])
    shape = session.get_inputs()[0].shape
    if len(shape) != 4 or shape[2] != shape[3] or not isinstance(shape[2], int):
        sys.exit(f"{a.model}: expected a square input 1x3xSxS, found {shape}")
    size = shape[2]
    classes = [int(c) for c in a.classes.split(",")]
    if a.sequence:
        images = rgb_list(a.sequence)
        out = a.out or os.path.join(a.sequence, "labels")
    elif a.image:
        images, out = a.image, a.out
    else:
        sys.exit("give --sequence or --image")
    images = images[: a.limit] if a.limit else images
    if out:
        os.makedirs(out, exist_ok=True)
    total = 0
    for k, path in enumerate(images):
        try:
            rgb = np.asarray(Image.open(path).convert("RGB"))
        except OSError as e:
            print(f"warning: {path}: {e}; no labels written", file=sys.stderr)
            continue
        rows = detect(session, rgb, size, classes, a.conf, a.iou)
        total += len(rows)
        text = "".join(f"{c} {x:.6f} {y:.6f} {w:.6f} {h:.6f} {s:.4f}\n" for c, x, y, w, h, s in rows)
        if out:
            stem = os.path.splitext(os.path.basename(path))[0]
            with open(os.path.join(out, stem + ".txt"), "w") as f:
                f.write(text)
        else:
            print(f"{path}: {len(rows)} boxes" + "".join(f"\n  {r[0]} conf {r[5]:.2f}" for r in rows))
        if out and (k + 1) % 100 == 0:
            print(f"{k + 1}/{len(images)} images", file=sys.stderr)
    if out:
        print(f"{len(images)} images, {total} boxes -> {out}")


if __name__ == "__main__":
    main()
