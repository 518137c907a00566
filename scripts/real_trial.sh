#!/usr/bin/env bash
# Real footage end to end: the Pose2Sim "balancing" trial (4 calibrated portrait cameras, 60 fps, 100 frames).
# Usage: scripts/real_trial.sh [SEQDIR] [OUT]
#   SEQDIR defaults to ../shared/data/pose2sim-balancing when it exists, else the trial is fetched from PyPI
#   (`mvpose fetch-demo pose2sim`, the pose2sim wheel, no install) into OUT/balancing.
#   LIBRARY=FILE picks the exemplar library (default: OUT/tiny.h5, built here in seconds);
#   CONFIG=FILE the estimate preset (default configs/estimate/fast.toml).
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
bin="$here/.venv/bin"
out="${2:-out/real}"
seq="${1:-}"
if [ -z "$seq" ]; then
    if [ -d "$here/../shared/data/pose2sim-balancing" ]; then
        seq="$here/../shared/data/pose2sim-balancing"
    else
        seq="$out/balancing"
        [ -d "$seq" ] || "$bin/mvpose" fetch-demo pose2sim "$seq"
    fi
fi
mkdir -p "$out"
"$bin/mvpose" check-sequence "$seq"
library="${LIBRARY:-$out/tiny.h5}"
[ -f "$library" ] || "$bin/mvpose" build-library --config "$here/configs/library/tiny.toml" --out "$library"
rm -rf "$out/estimate"
"$bin/mvpose" estimate --seq "$seq" --library "$library" --out "$out/estimate" \
    --config "${CONFIG:-$here/configs/estimate/fast.toml}"
"$bin/mvpose" render --seq "$seq" --results "$out/estimate" --png-every 10
echo "results: $out/estimate/ (poses.trc, poses.c3d, poses.bvh, poses.json, poses.csv); overlay: $out/estimate/overlay.mp4"
