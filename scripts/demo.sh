#!/usr/bin/env bash
# The README's main job on the embedded default data: simulate the smoke sequence (3 cameras,
# 1.5 s, busy platform), build the tiny exemplar library, and estimate the 3D pose in every frame.
set -euo pipefail
out="${1:-out}"
bin="$(dirname "$0")/../.venv/bin"
"$bin/mvpose" simulate --config configs/sim/smoke.toml --out "$out/sim" --preview --overwrite
"$bin/mvpose" build-library --config configs/library/tiny.toml --out "$out/tiny.h5"
rm -rf "$out/estimate"
"$bin/mvpose" estimate --seq "$out/sim/smoke" --library "$out/tiny.h5" --out "$out/estimate" \
    --config configs/estimate/fast.toml
# The paper's metric (eq. 7, cm): best whole trajectory, on-line estimate and best single-frame hypothesis.
"$bin/mvpose" eval --gt "$out/sim/smoke" --pred "trajectory=$out/estimate" \
    --pred "online=$out/estimate/poses_online.csv" --pred "single-frame=$out/estimate/poses_single_frame.csv"
echo "contact sheet: $out/sim/smoke/preview.png; results: $out/estimate/"
