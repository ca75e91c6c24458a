#!/usr/bin/env python3
"""One mode against another over many sequences, paired by sequence, from `bench slam` reports.

One sequence cannot settle a 5% difference between two dynamic filters: a single run moves by
that much with which static features are drawn. Many seeds of the same scenario can, if the
two sides are paired by sequence. This script reads the runs.csv of `gyslam bench slam`
reports (sequential runs are bit-reproducible, so one run a cell is enough), pairs the two
sides' ATE RMSE per sequence (the median where a cell has several runs), and gives per group
of sequences:

- the geometric mean of B / A, and on how many sequences B is lower;
- the Wilcoxon signed-rank test of the log ratios (two-sided, scipy.stats.wilcoxon);
- a picture of every sequence's ratio.

Sides are REPORT_DIR:MODE (e.g. `rep_base:box`); a side may list several report folders
joined by `+` (their sequences together). Groups are substrings of the sequence names.

Usage: python3 bench/paired_reports.py --a rep_base:box --b rep_new:box-depth [--b rep_old:box-depth]
       [--names box,box-depth,...] [--groups sitting_halfsphere,sitting_static] [--out OUT]
Writes OUT.md and OUT.png (default bench/out/paired). Needs scipy and matplotlib.
"""
import argparse
import csv
import math
import os
import statistics
import sys


def read_side(spec):
    """{sequence: median ATE RMSE (m)} of one mode over one or more report folders."""
    folders, sep, mode = spec.rpartition(":")
    if not sep or not folders or not mode:
        sys.exit(f"{spec}: expected REPORT_DIR:MODE")
    runs = {}
    for folder in folders.split("+"):
        path = os.path.join(folder, "runs.csv")
        try:
            with open(path, newline="") as f:
                for line, row in enumerate(csv.DictReader(f), start=2):
                    if row.get("mode") != mode:
                        continue
                    try:
                        runs.setdefault(row["sequence"], []).append(float(row["ate_rmse"]))
                    except (KeyError, ValueError) as e:
                        sys.exit(f"{path}:{line}: bad ate_rmse ({e})")
        except OSError as e:
            sys.exit(f"{path}: {e}")
    if not runs:
        sys.exit(f"{spec}: no runs of mode {mode}")
    return {s: statistics.median(v) for s, v in runs.items()}


def summary(ratios):
    from scipy.stats import wilcoxon

    logs = [math.log(r) for r in ratios]
    p = wilcoxon(logs).pvalue if len(logs) >= 2 and any(logs) else float("nan")
    return math.exp(statistics.mean(logs)), sum(r < 1 for r in ratios), min(ratios), max(ratios), p


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--a", required=True, help="the reference side, REPORT_DIR[+REPORT_DIR]:MODE")
    ap.add_argument("--b", required=True, action="append", help="a side to compare with it (repeatable)")
    ap.add_argument("--names", help="comma-separated labels, the reference first")
    ap.add_argument("--groups", default="", help="comma-separated substrings of sequence names")
    ap.add_argument("--out", default="bench/out/paired")
    args = ap.parse_args()

    sides = [args.a] + args.b
    names = args.names.split(",") if args.names else sides
    if len(names) != len(sides):
        sys.exit(f"--names has {len(names)} labels for {len(sides)} sides")
    values = [read_side(s) for s in sides]
    common = sorted(set.intersection(*(set(v) for v in values)))
    if not common:
        sys.exit("the sides share no sequence")
    groups = [g for g in args.groups.split(",") if g] or [""]

    lines = [
        f"ATE RMSE (mm) per sequence, and each side against {names[0]} (ratio of ATE RMSE).",
        "",
        "| sequence | " + " | ".join(names) + " | " + " | ".join(f"{n} / {names[0]}" for n in names[1:]) + " |",
        "|---" * (2 * len(names)) + "|",
    ]
    for s in common:
        cells = [f"{v[s] * 1e3:.2f}" for v in values]
        ratios = [f"{v[s] / values[0][s]:.3f}" for v in values[1:]]
        lines.append(f"| {s} | " + " | ".join(cells + ratios) + " |")
    lines += ["", "| sequences | side | geometric mean | lower | range | Wilcoxon p |", "|---|---|---|---|---|---|"]
    for g in groups + ([""] if groups != [""] else []):
        seqs = [s for s in common if g in s]
        if not seqs:
            continue
        for name, v in zip(names[1:], values[1:]):
            gm, lower, lo, hi, p = summary([v[s] / values[0][s] for s in seqs])
            label = f"{g or 'all'} ({len(seqs)})"
            lines.append(f"| {label} | {name} / {names[0]} | {gm:.3f} | {lower} of {len(seqs)} | {lo:.2f}-{hi:.2f} | {p:.3g} |")
    text = "\n".join(lines) + "\n"
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out + ".md", "w") as f:
        f.write(text)
    print(text)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6, 0.45 * len(common)), 4))
    width = 0.8 / max(1, len(values) - 1)
    for k, (name, v) in enumerate(zip(names[1:], values[1:])):
        xs = [i + (k - (len(values) - 2) / 2) * width for i in range(len(common))]
        ax.plot(xs, [v[s] / values[0][s] for s in common], "o", label=f"{name} / {names[0]}")
    ax.axhline(1.0, color="black", lw=0.8)
    ax.set_xticks(range(len(common)))
    ax.set_xticklabels(common, rotation=70, ha="right", fontsize=7)
    ratios = [v[s] / values[0][s] for v in values[1:] for s in common]
    ax.set_ylim(min(0.9, min(ratios) - 0.05), max(1.1, max(ratios) + 0.05))
    ax.set_ylabel(f"ATE RMSE / {names[0]}'s")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out + ".png", dpi=120)
    print(f"wrote {args.out}.md and {args.out}.png")


if __name__ == "__main__":
    main()
