#!/usr/bin/env bash
# Real footage end to end: the Pose2Sim "balancing" trial (4 calibrated portrait cameras, 60 fps, 100 frames).
# Usage: scripts/real_trial.sh [SEQDIR] [OUT]
#   SEQDIR defaults to ../shared/data/pose2sim-balancing when it exists, else the trial is fetched from PyPI
#   (`mvpose fetch-demo pose2sim`, the pose2sim wheel, no install) into OUT/balancing.
#   The library is configs/library/standard.toml, built once into OUT/standard.h5 (about 6 minutes on two
#   cores) and reused by later runs. It is not trained: the models `mvpose train` learns from simulated
#   footage fit this trial worse than the untrained defaults (docs/facing.md).
#   LIBRARY=FILE picks another library (e.g. a tiny one: seconds to build, worse poses);
#   CONFIG=FILE the estimate preset (default: configs/estimate/fast.toml, whose arm search follows the trial's
#   raised and spread arms as well as balanced.toml's larger search does, at a third of its time).
#   KEYPOINTS2D=DIR per-camera 2D detections (OpenPose JSON layout) used as an extra cue and checked against
#   (default: SEQDIR/keypoints2d-blazepose or SEQDIR/keypoints2d when one exists).
#   DETECT=1 (make real-detect): without detections, detect them first with `mvpose detect-keypoints` (MediaPipe
#   Pose, the optional extra `keypoints`) in an environment of its own, .venv-keypoints (VENV_KEYPOINTS=DIR),
#   made on first use: the extra replaces OpenCV's headless build, so it is kept out of .venv.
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
library="${LIBRARY:-$out/standard.h5}"
if [ ! -f "$library" ]; then
    "$bin/mvpose" build-library --config "$here/configs/library/standard.toml" --out "$out/standard.partial.h5"
    mv "$out/standard.partial.h5" "$library"
fi
rm -rf "$out/estimate"
# 2D detections of the trial, when there are some (KEYPOINTS2D=DIR, or SEQDIR/keypoints2d-blazepose): an extra cue.
keypoints="${KEYPOINTS2D:-}"
for found in "$seq/keypoints2d-blazepose" "$seq/keypoints2d" "$out/keypoints2d"; do
    [ -z "$keypoints" ] && [ -d "$found" ] && keypoints="$found"
done
if [ -z "$keypoints" ] && [ "${DETECT:-0}" = 1 ]; then
    kvenv="${VENV_KEYPOINTS:-$here/.venv-keypoints}"
    if [ ! -x "$kvenv/bin/mvpose" ]; then
        echo "making $kvenv for the 2D detector (mvpose with the extra 'keypoints': MediaPipe Pose)"
        python3 -m venv "$kvenv"
        "$kvenv/bin/pip" install -q --upgrade pip
        "$kvenv/bin/pip" install -q -e "$here[keypoints]"
    fi
    "$kvenv/bin/mvpose" detect-keypoints --seq "$seq" --out "$out/keypoints2d.partial"
    mv "$out/keypoints2d.partial" "$out/keypoints2d"
    keypoints="$out/keypoints2d"
fi
cue=()
[ -n "$keypoints" ] && cue=(--keypoints2d "$keypoints")
config="${CONFIG:-$here/configs/estimate/fast.toml}"
echo "estimating with $config${keypoints:+ and the 2D detections in $keypoints}"
"$bin/mvpose" estimate --seq "$seq" --library "$library" --out "$out/estimate" --config "$config" "${cue[@]}"
[ -n "$keypoints" ] && "$bin/mvpose" eval --keypoints2d "$keypoints" --seq "$seq" --pred "$out/estimate" \
    --out "$out/estimate/keypoints2d_check"
"$bin/mvpose" render --seq "$seq" --results "$out/estimate" --png-every 10
echo "results: $out/estimate/ (poses.trc, poses.c3d, poses.bvh, poses.json, poses.csv); overlay: $out/estimate/overlay.mp4"
