#!/usr/bin/env bash
# The README's main job on the embedded default data: simulate the smoke sequence
# (3 cameras, 1.5 s) with a contact sheet, then check the written sequence folder.
set -euo pipefail
out="${1:-out}"
bin="$(dirname "$0")/../.venv/bin"
"$bin/mvpose" simulate --config configs/sim/smoke.toml --out "$out/sim" --preview --overwrite
"$bin/mvpose" check-sequence "$out/sim/smoke" --decode
echo "contact sheet: $out/sim/smoke/preview.png"
