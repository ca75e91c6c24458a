#!/usr/bin/env python3
"""gyslam's ORB extractor against OpenCV's ORB: speed and quality, side by side.

Speed: `gyslam bench orb --images DIR --json` (extraction only, after a warm-up) and
cv2.ORB_create(1000, 1.2, 8, fastThreshold=20).detectAndCompute on the same decoded grey
images, one thread each, interleaved over several rounds; medians.

Quality: image pairs related by known homographies (rotation up to +-35 degrees, scale
0.75-1.3, mild perspective, brightness/contrast change, Gaussian noise), seeded. For each
pair and each extractor: repeatability (share of keypoints whose projection lies within
2.5 px of a keypoint of the other image, among those that project inside it) and matching
score (mutual nearest-neighbour Hamming matches that are geometrically correct, over the
same count). Also checks that no image quarter is left without keypoints.

Usage: python3 bench/orb_vs_opencv.py [--gyslam target/release/gyslam] [--rounds 3] [--out bench/out]
Needs: pip install opencv-python-headless numpy matplotlib
"""
import argparse
import glob
import json
import os
import statistics
import subprocess
import tempfile
import time

import cv2
import numpy as np

EPS = 2.5
# Extra `gyslam orb` arguments (e.g. --exact-orb-slam), from --gyslam-args.
EXTRA_ARGS = []


def opencv_orb():
    return cv2.ORB_create(1000, 1.2, 8, fastThreshold=20)


def time_opencv(images, rounds_warm=3):
    orb = opencv_orb()
    for im in images[:rounds_warm]:
        orb.detectAndCompute(im, None)
    ms, n = [], []
    for im in images:
        t = time.perf_counter()
        k, _ = orb.detectAndCompute(im, None)
        ms.append((time.perf_counter() - t) * 1e3)
        n.append(len(k))
    return statistics.median(ms), float(np.percentile(ms, 90)), float(np.mean(n))


def gyslam_features(binary, path):
    out = subprocess.run([binary, "orb", "extract", path, "--json", *EXTRA_ARGS], capture_output=True, text=True, check=True)
    j = json.loads(out.stdout)
    pts = np.array([[k["x"], k["y"]] for k in j["keypoints"]], dtype=np.float64).reshape(-1, 2)
    desc = np.array([np.frombuffer(bytes.fromhex(d), dtype=np.uint8) for d in j["descriptors"]]).reshape(-1, 32)
    return pts, desc


def opencv_features(img):
    k, d = opencv_orb().detectAndCompute(img, None)
    pts = np.array([p.pt for p in k], dtype=np.float64).reshape(-1, 2)
    return pts, (d if d is not None else np.zeros((0, 32), np.uint8))


def project(h, pts):
    if len(pts) == 0:
        return pts
    p = np.hstack([pts, np.ones((len(pts), 1))]) @ h.T
    return p[:, :2] / p[:, 2:3]


def inside(pts, w, h, margin=16):
    return (pts[:, 0] >= margin) & (pts[:, 0] < w - margin) & (pts[:, 1] >= margin) & (pts[:, 1] < h - margin)


def hamming_matrix(a, b):
    x = np.unpackbits(a, axis=1).astype(np.int32)
    y = np.unpackbits(b, axis=1).astype(np.int32)
    return x.shape[1] - (x @ y.T + (1 - x) @ (1 - y).T)


def pair_quality(pa, da, pb, db, hmat, shape):
    h, w = shape
    pa_in_b = project(hmat, pa)
    keep_a = inside(pa_in_b, w, h) & inside(pa, w, h)
    pb_in_a = project(np.linalg.inv(hmat), pb)
    keep_b = inside(pb_in_a, w, h) & inside(pb, w, h)
    pa, da, pa_in_b = pa[keep_a], da[keep_a], pa_in_b[keep_a]
    pb, db = pb[keep_b], db[keep_b]
    denom = min(len(pa), len(pb))
    if denom == 0:
        return 0.0, 0.0
    dist = np.linalg.norm(pa_in_b[:, None, :] - pb[None, :, :], axis=2)
    repeat = (dist.min(axis=1) < EPS).sum()
    hm = hamming_matrix(da, db)
    nn_ab = hm.argmin(axis=1)
    nn_ba = hm.argmin(axis=0)
    mutual = np.where(nn_ba[nn_ab] == np.arange(len(pa)))[0]
    correct = (dist[mutual, nn_ab[mutual]] < EPS).sum()
    return min(repeat / denom, 1.0), correct / denom


def random_homography(rng, w, h):
    angle = rng.uniform(-35, 35)
    scale = rng.uniform(0.75, 1.3)
    a = cv2.getRotationMatrix2D((w / 2, h / 2), angle, scale)
    hm = np.vstack([a, [0, 0, 1]])
    persp = np.array([[1, 0, 0], [0, 1, 0], [rng.uniform(-2e-4, 2e-4), rng.uniform(-2e-4, 2e-4), 1]])
    c = np.array([[1, 0, w / 2], [0, 1, h / 2], [0, 0, 1]])
    return c @ persp @ np.linalg.inv(c) @ hm, angle, scale


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gyslam", default="target/release/gyslam")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--pairs", type=int, default=24)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--images", default="../shared/data/icl_livingroom1_micro/rgb")
    ap.add_argument("--extra", default="../shared/data/tum_fr3_frame/TUM_color.png")
    ap.add_argument("--out", default="bench/out")
    ap.add_argument("--gyslam-args", default="", help="extra arguments for gyslam orb, e.g. '--exact-orb-slam'")
    a = ap.parse_args()
    EXTRA_ARGS.extend(a.gyslam_args.split())
    os.makedirs(a.out, exist_ok=True)
    cv2.setNumThreads(1)
    files = sorted(glob.glob(os.path.join(a.images, "*.jpg")) + glob.glob(os.path.join(a.images, "*.png")))
    with tempfile.TemporaryDirectory() as tmp:
        # Same decoded grey images for both: written as PNG, read by each tool.
        grey_dir = os.path.join(tmp, "grey")
        os.makedirs(grey_dir)
        images = []
        for f in files + ([a.extra] if os.path.isfile(a.extra) else []):
            g = cv2.cvtColor(cv2.imread(f), cv2.COLOR_BGR2GRAY)
            cv2.imwrite(os.path.join(grey_dir, f"{len(images):04d}.png"), g)
            images.append(g)
        speed = {"opencv": [], "gyslam": [], "gyslam_2_threads": []}
        for _ in range(a.rounds):
            speed["opencv"].append(time_opencv(images))
            for key, threads in [("gyslam", 1), ("gyslam_2_threads", 2)]:
                out = subprocess.run([a.gyslam, "bench", "orb", "--images", grey_dir, "--threads", str(threads), "--json", *EXTRA_ARGS], capture_output=True, text=True, check=True)
                j = json.loads(out.stdout)
                speed[key].append((j["ms_per_frame_median"], j["ms_per_frame_p90"], j["features_mean"]))
        summary = {k: {"ms_per_frame_median": statistics.median(v[0] for v in vals), "ms_per_frame_p90": statistics.median(v[1] for v in vals), "features_mean": vals[0][2]} for k, vals in speed.items()}
        summary["speedup_1_thread"] = summary["opencv"]["ms_per_frame_median"] / summary["gyslam"]["ms_per_frame_median"]
        summary["speedup_2_threads"] = summary["opencv"]["ms_per_frame_median"] / summary["gyslam_2_threads"]["ms_per_frame_median"]

        rng = np.random.default_rng(a.seed)
        quality = {"opencv": {"repeatability": [], "matching_score": []}, "gyslam": {"repeatability": [], "matching_score": []}}
        empty_quarters = {"opencv": 0, "gyslam": 0}
        bases = [images[i] for i in np.linspace(0, len(images) - 1, min(a.pairs, len(images))).astype(int)]
        for k in range(a.pairs):
            base = bases[k % len(bases)]
            h, w = base.shape
            hm, angle, scale = random_homography(rng, w, h)
            warped = cv2.warpPerspective(base, hm, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            alpha, beta = rng.uniform(0.7, 1.3), rng.uniform(-30, 30)
            warped = np.clip(warped.astype(np.float32) * alpha + beta + rng.normal(0, 3, warped.shape), 0, 255).astype(np.uint8)
            pa_path = os.path.join(tmp, f"a{k}.png")
            pb_path = os.path.join(tmp, f"b{k}.png")
            cv2.imwrite(pa_path, base)
            cv2.imwrite(pb_path, warped)
            for name, feats in [("opencv", lambda p, im: opencv_features(im)), ("gyslam", lambda p, im: gyslam_features(a.gyslam, p))]:
                pa, da = feats(pa_path, base)
                pb, db = feats(pb_path, warped)
                r, m = pair_quality(pa, da, pb, db, hm, (h, w))
                quality[name]["repeatability"].append(r)
                quality[name]["matching_score"].append(m)
                for x0, y0 in [(0, 0), (w // 2, 0), (0, h // 2), (w // 2, h // 2)]:
                    q = (pa[:, 0] >= x0) & (pa[:, 0] < x0 + w // 2) & (pa[:, 1] >= y0) & (pa[:, 1] < y0 + h // 2)
                    empty_quarters[name] += int(q.sum() == 0)
        qsum = {n: {m: float(np.mean(v)) for m, v in q.items()} for n, q in quality.items()}
    report = {"images": len(images), "rounds": a.rounds, "speed": summary, "quality_mean": qsum, "pairs": a.pairs, "empty_quarters_over_base_images": empty_quarters}
    with open(os.path.join(a.out, "orb_vs_opencv.json"), "w") as f:
        json.dump(report, f, indent=2)
    print(json.dumps(report, indent=2))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    names = ["opencv", "gyslam", "gyslam_2_threads"]
    labels = ["OpenCV ORB (1 thread)", "gyslam (1 thread)", "gyslam (2 threads)"]
    ax[0].bar(labels, [summary[n]["ms_per_frame_median"] for n in names], color=["tab:blue", "tab:orange", "tab:green"])
    ax[0].set_ylabel("ms per 640x480 frame (median)")
    ax[0].set_title(f"ORB extraction, {len(images)} frames, {a.rounds} rounds")
    x = np.arange(2)
    for i, n in enumerate(["opencv", "gyslam"]):
        ax[1].bar(x + (i - 0.5) * 0.35, [qsum[n]["repeatability"], qsum[n]["matching_score"]], 0.35, label=labels[i])
    ax[1].set_xticks(x, ["repeatability", "matching score (MNN)"])
    ax[1].set_title(f"{a.pairs} homography pairs (rot +-35 deg, scale 0.75-1.3, light, noise)")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "orb_vs_opencv.png"), dpi=110)


if __name__ == "__main__":
    main()
