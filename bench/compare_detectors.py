#!/usr/bin/env python3
"""Two or more detector files side by side: held-out mAP, and what each does to SLAM.

A detector file that scores a higher mAP does not always make the SLAM benchmark better (the
twentieth session's round in docs/BENCHMARKS.md: +0.008 mAP@0.5, and box-depth behind box on
walking xyz in every run). Choosing the file to ship therefore takes both checks, and this
script runs them the same way every time:

1. `gyslam val --data D --weights W --json` for every held-out data.yaml D and file W
   (val.py's thresholds, the size the file was trained at);
2. `gyslam bench slam --suite S --sequences Q --runs N --modes box,box-depth --detector gy:W`
   for every file, one sequence at a time with the files alternating, so that a slow hour of
   a shared machine falls on all of them (ATE is all but deterministic between threaded runs,
   the per-frame milliseconds are not);
3. per sequence and file, the runs' median ATE RMSE [min-max] for each mode, box-depth / box
   with its rank test as `bench slam` writes it (ate_rank_tests.csv), each file's box-depth
   against the first file's (Mann-Whitney U, two-sided, as scipy.stats.mannwhitneyu: exact
   without ties when a side has up to 8 runs, else the normal approximation with tie correction and
   continuity), and the median ms a frame;
4. issue 8's rules for each file: box-depth not behind box at p < 0.05 on any sequence, ahead
   of it on the sitting ones, and ms_per_frame.total <= 33 ms (threaded runs only).

Usage: python3 bench/compare_detectors.py --weights SHIPPED.safetensors,NEW.safetensors
       [--names shipped,new] --heldout A/data.yaml[,B/data.yaml] --suite SUITE_DIR
       [--sequences sim_fr3_sitting_static,...] [--runs 5] [--max-frames F] [--gyslam target/release/gyslam]
       [--out bench/out/compare_detectors]
Writes OUT/compare.md, OUT/compare.json, OUT/compare.png and the `bench slam` reports under
OUT/slam/<name>/<sequence>/. The first file is the reference. Needs matplotlib for the picture.
"""
import argparse
import csv
import json
import math
import os
import statistics
import subprocess
import sys

CLOSE_SEQUENCES = "sim_fr3_sitting_static,sim_fr3_sitting_halfsphere,sim_fr3_walking_halfsphere,sim_fr3_walking_xyz"
SIGNIFICANCE = 0.05
BUDGET_MS = 33.0


def run(cmd):
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    return out.stdout


def exact_upper_tail(n, m, u):
    """P(U >= u) without ties: the share of the C(n+m, n) orderings where U reaches u."""
    # counts[i][j] is the distribution of U over the orderings of i and j values.
    counts = {(0, j): {0: 1} for j in range(m + 1)}
    for i in range(1, n + 1):
        counts[(i, 0)] = {0: 1}
        for j in range(1, m + 1):
            dist = {}
            for value, c in counts[(i - 1, j)].items():  # the largest value from the first sample
                dist[value + j] = dist.get(value + j, 0) + c
            for value, c in counts[(i, j - 1)].items():  # ... or from the second
                dist[value] = dist.get(value, 0) + c
            counts[(i, j)] = dist
    dist = counts[(n, m)]
    return sum(c for value, c in dist.items() if value >= u) / math.comb(n + m, n)


def rank_test(a, b):
    """(U of a, two-sided p, median ratio a/b): the test `bench slam` writes to ate_rank_tests.csv."""
    u = sum(1.0 if x > y else 0.5 if x == y else 0.0 for x in a for y in b)
    n, m = len(a), len(b)
    pooled = sorted(a + b)
    ties = any(p == q for p, q in zip(pooled, pooled[1:]))
    if not ties and min(n, m) <= 8:
        larger = max(u, n * m - u)
        p = min(1.0, 2.0 * exact_upper_tail(n, m, int(larger)))
    else:
        # The normal approximation with tie correction and continuity (scipy's asymptotic method).
        total = n + m
        tie_term = 0.0
        i = 0
        while i < total:
            j = i
            while j + 1 < total and pooled[j + 1] == pooled[i]:
                j += 1
            t = j - i + 1
            tie_term += t ** 3 - t
            i = j + 1
        sigma = math.sqrt(n * m / 12.0 * ((total + 1) - tie_term / (total * (total - 1))))
        if sigma == 0.0:
            p = 1.0
        else:
            z = (max(u, n * m - u) - n * m / 2.0 - 0.5) / sigma
            p = min(1.0, math.erfc(z / math.sqrt(2.0)))
    return u, p, statistics.median(a) / statistics.median(b)


def verdict(u, p, n, m):
    if p >= SIGNIFICANCE:
        return "within the spread"
    return "lower" if u < n * m / 2.0 else "higher"


def read_runs(report):
    ate, ms = {}, {}
    with open(os.path.join(report, "runs.csv")) as f:
        for r in csv.DictReader(f):
            key = (r["sequence"], r["mode"])
            ate.setdefault(key, []).append(float(r["ate_rmse"]) * 1e3)
            ms.setdefault(key, []).append(float(r["ms_total"]))
    return ate, ms


def spread(values):
    return f"{statistics.median(values):.2f} [{min(values):.2f}-{max(values):.2f}]"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", required=True, help="comma-separated weights files; the first is the reference")
    ap.add_argument("--names", help="comma-separated labels (default: file names)")
    ap.add_argument("--heldout", required=True, help="comma-separated data.yaml files of held-out sets")
    ap.add_argument("--suite", required=True, help="a folder of sequences (`gyslam sim suite`)")
    ap.add_argument("--sequences", default=CLOSE_SEQUENCES,
                    help="comma-separated sequence folders (default: the four where box and box-depth are close)")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--sequential", action="store_true",
                    help="bit-reproducible runs (one is enough); for many sequences, e.g. a set of seeds")
    ap.add_argument("--max-frames", type=int, help="stop each run after this many frames (a quick try of the script)")
    ap.add_argument("--gyslam", default="target/release/gyslam")
    ap.add_argument("--out", default="bench/out/compare_detectors")
    a = ap.parse_args()
    weights = a.weights.split(",")
    names = a.names.split(",") if a.names else [os.path.splitext(os.path.basename(w))[0] for w in weights]
    if len(names) != len(weights) or len(set(names)) != len(names):
        sys.exit("--names needs one distinct label per weights file")
    if len(weights) < 2:
        sys.exit("--weights needs at least two files to compare")
    for path in weights + a.heldout.split(","):
        if not os.path.isfile(path):
            sys.exit(f"{path}: no such file")
    if a.runs < 1:
        sys.exit("--runs must be at least 1")
    heldout = a.heldout.split(",")
    sequences = a.sequences.split(",")
    for s in sequences:
        if not os.path.isdir(os.path.join(a.suite, s)):
            sys.exit(f"{os.path.join(a.suite, s)}: no such sequence folder")
    os.makedirs(a.out, exist_ok=True)

    maps = {}
    for name, w in zip(names, weights):
        for d in heldout:
            result = json.loads(run([a.gyslam, "val", "--data", d, "--weights", w, "--json"]))
            maps[(name, d)] = result
            print(f"{name} on {d}: mAP@0.5 {result['map50']:.3f}, mAP@0.5:0.95 {result['map']:.3f}", flush=True)

    ate, ms = {}, {}
    for s in sequences:
        for name, w in zip(names, weights):
            report = os.path.join(a.out, "slam", name, s)
            cmd = [a.gyslam, "bench", "slam", "--suite", a.suite, "--sequences", s, "--runs", str(a.runs),
                   "--modes", "box,box-depth", "--detector", f"gy:{w}", "--out", report]
            if a.max_frames:
                cmd += ["--max-frames", str(a.max_frames)]
            if a.sequential:
                cmd.append("--sequential")
            run(cmd)
            file_ate, file_ms = read_runs(report)
            for (seq, mode), values in file_ate.items():
                ate[(name, seq, mode)] = values
                ms[(name, seq, mode)] = file_ms[(seq, mode)]
            print(f"{name} on {s}: box {spread(ate[(name, s, 'box')])} mm, "
                  f"box-depth {spread(ate[(name, s, 'box-depth')])} mm", flush=True)

    sequential = a.sequential
    rows, rules = [], {}
    for name in names:
        problems = []
        for s in sequences:
            box, depth = ate[(name, s, "box")], ate[(name, s, "box-depth")]
            u, p, ratio = rank_test(depth, box)
            within = verdict(u, p, len(depth), len(box))
            row = {"file": name, "sequence": s, "box": box, "box_depth": depth,
                   "box_depth_over_box": ratio, "p": p, "verdict": within,
                   "ms_total": statistics.median(ms[(name, s, "box-depth")])}
            if name != names[0]:
                ref = ate[(names[0], s, "box-depth")]
                ru, rp, rratio = rank_test(depth, ref)
                row.update({"box_depth_over_reference": rratio, "p_reference": rp,
                            "verdict_reference": verdict(ru, rp, len(depth), len(ref))})
            rows.append(row)
            if within == "higher":
                problems.append(f"box-depth behind box on {s} ({ratio:.2f}x, p {p:.2g})")
            if "sitting" in s and ratio >= 1.0:
                problems.append(f"box-depth not ahead of box on {s} ({ratio:.2f}x)")
            if not sequential and row["ms_total"] > BUDGET_MS:  # one thread runs the stages in turn
                problems.append(f"{row['ms_total']:.1f} ms a frame on {s} (budget {BUDGET_MS:.0f})")
        rules[name] = problems

    short = lambda s: s.replace("sim_fr3_", "").replace("sim_", "").replace("_", " ")
    lines = ["# Detector files side by side", "",
             f"`python3 bench/compare_detectors.py --weights {a.weights} --names {','.join(names)} "
             f"--heldout {a.heldout} --suite {a.suite} --sequences {a.sequences} --runs {a.runs}"
             + (f" --max-frames {a.max_frames}" if a.max_frames else "")
             + (" --sequential" if a.sequential else "") + "`", "",
             "## Held-out mAP (`gyslam val`, val.py's thresholds)", "",
             "| file | " + " | ".join(f"{d}: mAP@0.5 / @0.5:0.95" for d in heldout) + " |",
             "|---|" + "---|" * len(heldout)]
    for name in names:
        cells = [f"{maps[(name, d)]['map50']:.3f} / {maps[(name, d)]['map']:.3f}" for d in heldout]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    kind = "sequential" if a.sequential else "threaded"
    lines += ["", f"## SLAM: ATE RMSE in mm, median [min-max] of {a.runs} {kind} runs", "",
              "| sequence | file | box | box-depth | box-depth / box (p) | box-depth / "
              f"{names[0]}'s (p) | box-depth ms a frame |", "|---|---|---|---|---|---|---|"]
    for row in sorted(rows, key=lambda r: (sequences.index(r["sequence"]), names.index(r["file"]))):
        ref = (f"{row['box_depth_over_reference']:.2f} ({row['p_reference']:.2g})"
               if "p_reference" in row else "-")
        lines.append(f"| {short(row['sequence'])} | {row['file']} | {spread(row['box'])} | "
                     f"{spread(row['box_depth'])} | {row['box_depth_over_box']:.2f} ({row['p']:.2g}) | "
                     f"{ref} | {row['ms_total']:.1f} |")
    across = across_sequences(names, sequences, ate)
    lines += ["", "## Across the sequences: geometric mean of the ratios of medians (ratio < 1 on how many)", "",
              f"| file | box-depth / box | box-depth / {names[0]}'s box-depth | box / {names[0]}'s box |",
              "|---|---|---|---|"]
    for name in names:
        c = across[name]
        ref = lambda key: f"{c[key][0]:.3f} ({c[key][1]}/{len(sequences)})" if key in c else "-"
        lines.append(f"| {name} | {ref('depth_over_box')} | {ref('depth_over_reference')} | {ref('box_over_reference')} |")
    lines += ["", "## Issue 8's rules", ""]
    for name in names:
        lines.append(f"- {name}: " + ("all met" if not rules[name] else "; ".join(rules[name])))
    with open(os.path.join(a.out, "compare.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(a.out, "compare.json"), "w") as f:
        json.dump({"map": [{"file": n, "data": d, "map50": m["map50"], "map": m["map"]}
                           for (n, d), m in maps.items()],
                   "slam": rows, "across_sequences": across, "rules": rules}, f, indent=1)
    print("\n".join(lines))
    plot(a.out, names, sequences, ate, short)


def across_sequences(names, sequences, ate):
    """Per file: (geometric mean, count below 1) of box-depth / box, and of each mode against the
    first file's, over the sequences' medians (as `bench slam`'s across_sequences.csv)."""
    def summary(ratios):
        return (math.exp(sum(math.log(r) for r in ratios) / len(ratios)), sum(r < 1.0 for r in ratios))

    med = lambda name, s, mode: statistics.median(ate[(name, s, mode)])
    out = {}
    for name in names:
        out[name] = {"depth_over_box": summary([med(name, s, "box-depth") / med(name, s, "box") for s in sequences])}
        if name != names[0]:
            out[name]["depth_over_reference"] = summary(
                [med(name, s, "box-depth") / med(names[0], s, "box-depth") for s in sequences])
            out[name]["box_over_reference"] = summary([med(name, s, "box") / med(names[0], s, "box") for s in sequences])
    return out


def plot(out, names, sequences, ate, short):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is missing: no compare.png (pip install matplotlib)", file=sys.stderr)
        return
    cols = min(5, len(sequences))
    rows = math.ceil(len(sequences) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 3.2 * rows), squeeze=False)
    for ax in axes.flat[len(sequences):]:
        ax.set_visible(False)
    for ax, s in zip(axes.flat, sequences):
        for k, mode in enumerate(["box", "box-depth"]):
            for i, name in enumerate(names):
                values = ate[(name, s, mode)]
                x = k * (len(names) + 1) + i
                ax.scatter([x] * len(values), values, s=14, color=f"C{i}", label=name if k == 0 else None)
                ax.hlines(statistics.median(values), x - 0.35, x + 0.35, color=f"C{i}")
        ax.set_xticks([(len(names) - 1) / 2, len(names) + 1 + (len(names) - 1) / 2], ["box", "box-depth"])
        ax.set_title(short(s), fontsize=10)
        if ax in axes[:, 0]:
            ax.set_ylabel("ATE RMSE (mm)")
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "compare.png"), dpi=110)


if __name__ == "__main__":
    main()
