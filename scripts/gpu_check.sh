#!/usr/bin/env bash
# One-off check of training's GPU path (issue 6) on a machine with an NVIDIA GPU and driver:
# the GPU's dense convolutions against the CPU's (layer by layer, then one whole GY training
# step), and the step time on each device (medians of 5 steps, batch 16 at 320).
#
#   scripts/gpu_check.sh prepare   # here: build with --features cuda and put stripped
#                                  # binaries in target/gpu-check/ (about 18 MB)
#   scripts/gpu_check.sh           # there: run the check with target/gpu-check/'s binaries
#                                  # (or, without them, build first: needs crates.io)
set -euo pipefail
cd "$(dirname "$0")/.."
out=target/gpu-check
if [ "${1:-}" = prepare ]; then
    cargo build --release -p gyslam --features cuda
    test_bin=$(cargo test --release -p gy-detect --features cuda --lib --no-run --message-format=json |
        python3 -c 'import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "gy_detect":
        print(m["executable"])' | tail -1)
    mkdir -p "$out"
    strip -o "$out/gyslam" target/release/gyslam
    strip -o "$out/gy_detect-test" "$test_bin"
    ls -l "$out"
    exit 0
fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
if [ ! -x "$out/gyslam" ]; then
    scripts/gpu_check.sh prepare
fi
"$out/gy_detect-test" conv_gpu device --nocapture
for device in cpu cuda; do
    "$out/gyslam" bench train --model gy --imgsz 320 --batch 16 --runs 5 --device "$device"
done
