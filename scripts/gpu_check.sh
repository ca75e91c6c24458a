#!/usr/bin/env bash
# One-off check of training's GPU path (issue 6) on a machine with an NVIDIA GPU and driver:
# the GPU's dense convolutions against the CPU's (layer by layer, then one whole GY training
# step), and the step time on each device (medians of 5 steps, batch 16 at 320).
#
#   scripts/gpu_check.sh                 # builds with --features cuda first (needs crates.io)
#   BIN=gyslam TEST=gy_detect-test scripts/gpu_check.sh   # binaries built elsewhere with
#       `cargo build --release -p gyslam --features cuda` and
#       `cargo test --release -p gy-detect --features cuda --lib --no-run`
set -euo pipefail
cd "$(dirname "$0")/.."
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader || true
if [ -z "${BIN:-}" ]; then
    cargo build --release -p gyslam --features cuda
    BIN=target/release/gyslam
fi
if [ -n "${TEST:-}" ]; then
    "$TEST" conv_gpu device --nocapture
else
    cargo test --release -p gy-detect --features cuda --lib -- conv_gpu device --nocapture
fi
for device in cpu cuda; do
    "$BIN" bench train --model gy --imgsz 320 --batch 16 --runs 5 --device "$device"
done
