#!/usr/bin/env python3
"""gyslam's dense mapping against PCL's and OctoMap's own tools, side by side, on the same data.

1. Simulates a walking-people sequence (gyslam sim) and takes every 15th frame as a keyframe at
   its ground-truth pose (`gyslam bench dense --out`), which writes each keyframe's raw cloud
   (raw_KKK.pcd) and the octree scans (scans.txt, world frame).
2. Filters: per keyframe cloud, `gyslam cloud sor|voxel --json` (filter time, without I/O)
   against pcl_outlier_removal / pcl_voxel_grid (their printed "Computing ... [done, X ms"),
   interleaved, --rounds times; point counts must agree within 0.5%. Also on a whole-map
   cloud (OUT/map/cloud.pcd of a run without a detector).
3. Octree: building the tree from all scans, `gyslam bench dense` against OctoMap 1.9's
   insertPointCloud (crates/gy-dense/tests/octomap/reference.cpp, compiled with g++ -O2),
   same scans, same node count required.
4. The thread in a real run: `gyslam run --detector labels` (threaded) -> stats.json's dense
   section (ms per keyframe, dropped keyframes), and `gyslam eval cloud` accuracy with and
   without the detector.

PCL's filters run on one thread; gyslam's SOR uses every core (rayon), so it is also timed
with RAYON_NUM_THREADS=1.

Usage: python3 bench/dense_vs_pcl_octomap.py [--gyslam target/release/gyslam] [--rounds 3]
       [--out bench/out/dense] [--png docs/img/dense_bench.png]
Needs: pcl-tools, liboctomap-dev, g++, pip install matplotlib
"""
import argparse
import glob
import json
import os
import re
import statistics
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def sh(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)


def pcl_ms(output):
    """The compute time and output count PCL's tools print ('[done, X ms : N points')."""
    line = next(l for l in output.splitlines() if "Computing" in l)
    m = re.search(r"\[done, ([0-9.]+) ms : (\d+) points", line)
    return float(m.group(1)), int(m.group(2))


def ours(gyslam, tool, src, dst, *flags, threads=None):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads)) if threads else None
    out = sh([gyslam, "cloud", tool, src, dst, "--json", *flags], env=env).stdout
    v = json.loads(out)
    return v["ms"], v["points_out"]


def theirs(tool, src, dst, *flags):
    r = sh([tool, src, dst, *flags])
    return pcl_ms(r.stdout + r.stderr)


def compare_filters(gyslam, clouds, rounds, tmp):
    rows = {"sor": [], "voxel": []}
    for src in clouds:
        t = {"sor": ([], []), "voxel": ([], [])}
        one_thread = []
        counts = {}
        for _ in range(rounds):
            a = ours(gyslam, "sor", src, f"{tmp}/o.pcd", "--mean-k", "50", "--std-mul", "1.0")
            one_thread.append(ours(gyslam, "sor", src, f"{tmp}/o.pcd", "--mean-k", "50", "--std-mul", "1.0", threads=1)[0])
            b = theirs("pcl_outlier_removal", src, f"{tmp}/p.pcd", "-method", "statistical", "-mean_k", "50", "-std_dev_mul", "1.0")
            c = ours(gyslam, "voxel", src, f"{tmp}/o.pcd", "--leaf", "0.02")
            d = theirs("pcl_voxel_grid", src, f"{tmp}/p.pcd", "-leaf", "0.02,0.02,0.02")
            t["sor"][0].append(a[0]); t["sor"][1].append(b[0])
            t["voxel"][0].append(c[0]); t["voxel"][1].append(d[0])
            counts = {"sor": (a[1], b[1]), "voxel": (c[1], d[1])}
        for k in rows:
            o, p = counts[k]
            assert abs(o - p) <= 0.005 * max(p, 1), f"{src} {k}: ours {o} points, PCL {p}"
            rows[k].append({"cloud": os.path.basename(src), "ours_ms": statistics.median(t[k][0]),
                            "pcl_ms": statistics.median(t[k][1]), "ours_points": o, "pcl_points": p,
                            "ours_1thread_ms": statistics.median(one_thread) if k == "sor" else None})
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gyslam", default=os.path.join(ROOT, "target/release/gyslam"))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(ROOT, "bench/out/dense"))
    ap.add_argument("--png", default=os.path.join(ROOT, "docs/img/dense_bench.png"))
    ap.add_argument("--frames", type=int, default=450)
    args = ap.parse_args()
    g, out = args.gyslam, args.out
    os.makedirs(out, exist_ok=True)
    seq = f"{out}/seq"
    if not os.path.isdir(seq):
        sh([g, "sim", "--camera", "xyz", "--agents", "walking", "--frames", str(args.frames), "--seed", "4", "--out", seq])

    # The thread in real runs, with and without the detector.
    runs = {}
    for det in ["labels", "none"]:
        run = f"{out}/run_{det}"
        sh([g, "run", "--sequence", seq, "--out", run, "--detector", det])
        stats = json.load(open(f"{run}/stats.json"))
        acc = json.loads(sh([g, "eval", "cloud", "--cloud", f"{run}/map/cloud.pcd", "--reference", f"{seq}/scene_static.pcd",
                             "--est", f"{run}/trajectory.txt", "--gt", f"{seq}/groundtruth.txt", "--json"]).stdout)
        runs[det] = {"dense": stats["dense"], "accuracy": acc, "frames": stats["frames"], "wall_s": stats["wall_s"]}

    # Keyframes at ground-truth poses: stage times, raw clouds, scans.
    bd = f"{out}/keyframes"
    benches = [json.loads(sh([g, "bench", "dense", "--sequence", seq, "--out", bd, "--runs", "5", "--json"]).stdout)
               for _ in range(args.rounds)]
    ref = f"{out}/octomap_reference"
    sh(["g++", "-O2", "-std=c++14", os.path.join(ROOT, "crates/gy-dense/tests/octomap/reference.cpp"), "-o", ref,
        "-loctomap", "-loctomath"])
    octomap = []
    for _ in range(args.rounds):
        m = re.search(r"build_ms ([0-9.]+) size (\d+)", sh([ref, "bench", f"{bd}/scans.txt", "5"]).stdout)
        octomap.append((float(m.group(1)), int(m.group(2))))
    ours_build = statistics.median(b["octree_build_ms"] for b in benches)
    theirs_build = statistics.median(o[0] for o in octomap)
    assert benches[0]["octree_nodes"] == octomap[0][1], "node counts differ"

    clouds = sorted(glob.glob(f"{bd}/raw_*.pcd"))
    filters = compare_filters(g, clouds, args.rounds, out)
    whole = compare_filters(g, [f"{out}/run_none/map/cloud.pcd"], args.rounds, out)

    def med(rows, key):
        return statistics.median(r[key] for r in rows)

    summary = {
        "keyframes": benches[0]["keyframes"],
        "points_raw_median": benches[0]["points_raw"],
        "stage_ms_median": {k: statistics.median(b["ms_per_keyframe"][k] for b in benches) for k in benches[0]["ms_per_keyframe"]},
        "keyframe_interval_ms": benches[0]["keyframe_interval_ms"],
        "octree_build_ms": {"gyslam": ours_build, "octomap": theirs_build, "ratio": theirs_build / ours_build,
                            "nodes": benches[0]["octree_nodes"]},
        "sor_per_keyframe_ms": {"gyslam": med(filters["sor"], "ours_ms"), "gyslam_1thread": med(filters["sor"], "ours_1thread_ms"),
                                "pcl": med(filters["sor"], "pcl_ms")},
        "voxel_per_keyframe_ms": {"gyslam": med(filters["voxel"], "ours_ms"), "pcl": med(filters["voxel"], "pcl_ms")},
        "whole_map": {"points": whole["sor"][0]["ours_points"], "sor": whole["sor"][0], "voxel": whole["voxel"][0]},
        "counts_agree": True,
        "runs": runs,
    }
    json.dump(summary, open(f"{out}/summary.json", "w"), indent=1)
    print(json.dumps(summary, indent=1))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    labels = ["SOR k50\n(per keyframe)", "voxel 2 cm\n(per keyframe)", f"octree build\n({summary['keyframes']} keyframes)"]
    ours_v = [summary["sor_per_keyframe_ms"]["gyslam"], summary["voxel_per_keyframe_ms"]["gyslam"], ours_build]
    ref_v = [summary["sor_per_keyframe_ms"]["pcl"], summary["voxel_per_keyframe_ms"]["pcl"], theirs_build]
    x = range(len(labels))
    ax1.bar([i - 0.2 for i in x], ours_v, 0.4, label="gyslam")
    ax1.bar([i + 0.2 for i in x], ref_v, 0.4, label="PCL 1.13 / OctoMap 1.9")
    ax1.set_xticks(list(x), labels)
    ax1.set_ylabel("ms (median)")
    ax1.set_title("Same clouds, same scans")
    ax1.legend()
    stages = summary["stage_ms_median"]
    parts = [("back-projection", stages["back_project"]), ("SOR", stages["sor"]), ("voxel", stages["voxel"]),
             ("octree", stages["octree_insert"])]
    left = 0
    for name, v in parts:
        ax2.barh([0], [v], left=left, label=name)
        left += v
    ax2.axvline(summary["keyframe_interval_ms"], color="k", ls="--", label="keyframe interval")
    ax2.set_yticks([])
    ax2.set_xlabel("ms per keyframe (median)")
    ax2.set_title("Dense thread budget per keyframe")
    ax2.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    os.makedirs(os.path.dirname(args.png), exist_ok=True)
    fig.savefig(args.png, dpi=110)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
