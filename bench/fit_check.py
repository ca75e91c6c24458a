#!/usr/bin/env python3
"""Does a detector file score better on the images it was trained on than on others?

The question behind every "more data" or "more epochs" round: a file that scores far higher on
its own training images than on unseen ones is overfit (more, or more varied, data is the
lever); a file that scores the same on both is underfit (capacity, input size or a longer
optimisation is). `gyslam val` (val.py's thresholds: conf 0.001, IoU 0.6, the size the file was
trained at) is run for every file on every set, where a set is a split of a YOLO data.yaml,
optionally a slice of its sorted image names:

    NAME=DATA.yaml:SPLIT            every image of the split (train or val)
    NAME=DATA.yaml:SPLIT[A:B]       the images A..B of the split in name order (Python slice)

Usage: python3 bench/fit_check.py --weights models/gy-sim.safetensors[,other.safetensors]
       [--names shipped,other]
       --sets "trained on=det-w64s71/data.yaml:train,unseen=det-heldout-p/data.yaml:val"
       [--gyslam target/release/gyslam] [--out bench/out/fit_check]
Writes OUT/fit.md, OUT/fit.json and OUT/fit.png (mAP@0.5 and mAP@0.5:0.95, a bar per file and
set). A slice is validated through a temporary folder of symbolic links to its images and
labels. Needs matplotlib for the picture.
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp")


def read_data_yaml(path):
    """The keys of a YOLO data.yaml this script needs (path, train, val, nc, names), as text."""
    keys = {}
    with open(path) as f:
        for line in f:
            line = line.split("#", 1)[0].strip()
            if ":" in line:
                k, v = line.split(":", 1)
                keys[k.strip()] = v.strip()
    for k in ("train", "val", "nc", "names"):
        if k not in keys:
            sys.exit(f"{path}: no `{k}:` line")
    keys.setdefault("path", os.path.dirname(os.path.abspath(path)))
    return keys


def split_dir(data_yaml, split):
    keys = read_data_yaml(data_yaml)
    if split not in ("train", "val"):
        sys.exit(f"{data_yaml}: split `{split}` (train or val)")
    root = keys["path"]
    if not os.path.isabs(root):
        root = os.path.join(os.path.dirname(os.path.abspath(data_yaml)), root)
    d = keys[split]
    return keys, d if os.path.isabs(d) else os.path.join(root, d)


def parse_set(spec):
    m = re.fullmatch(r"([^=]+)=(.+?):(train|val)(?:\[(-?\d*):(-?\d*)\])?", spec.strip())
    if not m:
        sys.exit(f"--sets: `{spec}` is not NAME=DATA.yaml:SPLIT[A:B]")
    name, data, split, a, b = m.groups()
    sl = None if a is None else slice(int(a) if a else None, int(b) if b else None)
    return name.strip(), data, split, sl


def set_yaml(tmp, index, data, split, sl):
    """A data.yaml whose val split is the set's images (linked into tmp for a slice)."""
    keys, images = split_dir(data, split)
    names = sorted(n for n in os.listdir(images) if n.lower().endswith(IMAGE_EXTENSIONS))
    if sl is not None:
        names = names[sl]
        if not names:
            sys.exit(f"{data}:{split}: the slice selects no image")
        labels = os.path.join(os.path.dirname(os.path.dirname(images)), "labels", os.path.basename(images))
        root = os.path.join(tmp, f"set{index}")
        os.makedirs(os.path.join(root, "images", "val"))
        os.makedirs(os.path.join(root, "labels", "val"))
        for n in names:
            os.symlink(os.path.join(images, n), os.path.join(root, "images", "val", n))
            label = os.path.splitext(n)[0] + ".txt"
            if os.path.exists(os.path.join(labels, label)):
                os.symlink(os.path.join(labels, label), os.path.join(root, "labels", "val", label))
        images = os.path.join(root, "images", "val")
    path = os.path.join(tmp, f"set{index}.yaml")
    with open(path, "w") as f:
        f.write(f"path: {os.path.dirname(os.path.dirname(images))}\n")
        f.write(f"train: {images}\nval: {images}\nnc: {keys['nc']}\nnames: {keys['names']}\n")
    return path, len(names)


def val(gyslam, data_yaml, weights):
    out = subprocess.run([gyslam, "val", "--data", data_yaml, "--weights", weights, "--json"], capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"gyslam val --data {data_yaml} --weights {weights} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    return json.loads(out.stdout)


def plot(results, files, sets, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    width = 0.8 / len(sets)
    for ax, key, title in ((axes[0], "map50", "mAP@0.5"), (axes[1], "map", "mAP@0.5:0.95")):
        for j, (name, *_rest) in enumerate(sets):
            xs = [i + (j - (len(sets) - 1) / 2) * width for i in range(len(files))]
            ys = [results[f][name][key] for f, _ in files]
            ax.bar(xs, ys, width, label=name)
            for x, y in zip(xs, ys):
                ax.text(x, y + 0.005, f"{y:.3f}", ha="center", va="bottom", fontsize=7)
        ax.set_xticks(range(len(files)))
        ax.set_xticklabels([f for f, _ in files])
        ax.set_title(title)
        lo = min(results[f][s[0]][key] for f, _ in files for s in sets)
        ax.set_ylim(max(0.0, lo - 0.1), 1.0)
        ax.grid(axis="y", alpha=0.3)
    axes[1].legend(fontsize=8, loc="upper right")
    fig.suptitle("the same files on the images they were trained on and on others (gyslam val)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", required=True, help="comma-separated safetensors files")
    ap.add_argument("--names", help="comma-separated names of the files (default: their file names)")
    ap.add_argument("--sets", required=True, help="comma-separated NAME=DATA.yaml:SPLIT[A:B]")
    ap.add_argument("--gyslam", default="target/release/gyslam")
    ap.add_argument("--out", default="bench/out/fit_check")
    args = ap.parse_args()

    weights = args.weights.split(",")
    names = args.names.split(",") if args.names else [os.path.basename(w) for w in weights]
    if len(names) != len(weights):
        sys.exit("--names: one name per --weights file")
    for w in weights:
        if not os.path.exists(w):
            sys.exit(f"--weights: {w} does not exist")
    files = list(zip(names, weights))
    sets = [parse_set(s) for s in args.sets.split(",")]
    os.makedirs(args.out, exist_ok=True)

    results = {n: {} for n in names}
    with tempfile.TemporaryDirectory() as tmp:
        for k, (set_name, data, split, sl) in enumerate(sets):
            yaml_path, count = set_yaml(tmp, k, data, split, sl)
            for name, w in files:
                r = val(args.gyslam, yaml_path, w)
                r["images"] = count
                results[name][set_name] = r
                print(f"{name:>16} on {set_name:<24} ({count} images): mAP@0.5 {r['map50']:.3f}  mAP@0.5:0.95 {r['map']:.3f}", flush=True)

    classes = [c["class"] for c in results[names[0]][sets[0][0]]["per_class"]]
    lines = [
        "| file | set | images | P | R | mAP@0.5 | mAP@0.5:0.95 | " + " | ".join(f"class {c} AP@0.5" for c in classes) + " |",
        "|---|---|---|---|---|---|---|" + "---|" * len(classes),
    ]
    for name, _ in files:
        for set_name, *_rest in sets:
            r = results[name][set_name]
            per = {c["class"]: c for c in r["per_class"]}
            p = sum(c["p"] for c in r["per_class"]) / max(1, len(r["per_class"]))
            rc = sum(c["r"] for c in r["per_class"]) / max(1, len(r["per_class"]))
            cells = " | ".join(f"{per[c]['ap50']:.3f}" if c in per else "-" for c in classes)
            lines.append(f"| {name} | {set_name} | {r['images']} | {p:.3f} | {rc:.3f} | {r['map50']:.3f} | {r['map']:.3f} | {cells} |")
    with open(os.path.join(args.out, "fit.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(args.out, "fit.json"), "w") as f:
        json.dump({"files": dict(files), "sets": {s[0]: f"{s[1]}:{s[2]}" for s in sets}, "results": results}, f, indent=1)
    plot(results, files, sets, os.path.join(args.out, "fit.png"))
    print("\n".join(lines))
    print(f"wrote {args.out}/fit.md, fit.json, fit.png")


if __name__ == "__main__":
    main()
