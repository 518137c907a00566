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
"$bin/python" - "$out" <<'PY'
import sys
import numpy as np
from mvpose.sequence.pose_table import read_pose_table
out = sys.argv[1]
est = read_pose_table(f"{out}/estimate/poses.csv")
gt = read_pose_table(f"{out}/sim/smoke/groundtruth.csv")
err = 100 * np.linalg.norm(est.keypoints - gt.keypoints[gt.person == 0], axis=2).mean(axis=1)
print(f"mean pose error (eq. 7) against the ground truth: {np.nanmean(err):.1f} cm over {np.isfinite(err).sum()} frames")
PY
echo "contact sheet: $out/sim/smoke/preview.png; results: $out/estimate/"
