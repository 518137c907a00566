"""Time per frame and per stage of ``mvpose estimate`` (the paper's Table 4 breakdown) on a simulated sequence.

Builds the tiny library and simulates the smoke sequence in a temporary folder, then runs the
whole estimate with the fast and the paper presets.  Pass ``--library LIB.h5 --seq DIR`` to time
another library or sequence, and ``--presets`` for other presets (names under configs/estimate/ or
TOML paths).  The issue's platform-12 figures (docs/estimate_speed.md) come from

    python benchmarks/bench_estimate.py --library STANDARD.h5 --seq P12/seq01-gestures --frames 6
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from mvpose.estimate.estimate_config import load_estimate_config
from mvpose.estimate.run_estimate import estimate_sequence

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--library", type=Path, default=None)
    ap.add_argument("--seq", type=Path, default=None)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--presets", nargs="+", default=["fast", "paper"], help="preset names or TOML files")
    ap.add_argument("-j", "--jobs", type=int, default=2, help="threads, as `mvpose estimate -j` (default 2)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lib, seq = args.library, args.seq
        if lib is None:
            from mvpose.library.build import build_library
            from mvpose.library.library_config import load_library_config

            lib = build_library(load_library_config(ROOT / "configs/library/tiny.toml"), tmp / "tiny.h5").path
        if seq is None:
            from mvpose.simulate.sim_config import load_simulation_config
            from mvpose.simulate.simulator import simulate

            (s,) = simulate(load_simulation_config(ROOT / "configs/sim/smoke.toml"), tmp / "sim")
            seq = s.path
        # Warm-up: compile / load the kernels.
        estimate_sequence(
            seq,
            lib,
            tmp / "warm",
            config=load_estimate_config(ROOT / "configs/estimate/fast.toml"),
            frames=(0, 1),
            n_jobs=args.jobs,
        )
        for i, preset in enumerate(args.presets):
            path = Path(preset) if preset.endswith(".toml") else ROOT / f"configs/estimate/{preset}.toml"
            config = load_estimate_config(path)
            r = estimate_sequence(seq, lib, tmp / f"run{i}", config=config, frames=(0, args.frames), n_jobs=args.jobs)
            stages = ", ".join(f"{k} {1000 * v:.0f} ms" for k, v in r.stage_seconds.items())
            print(
                f"estimate ({preset} preset, {Path(lib).name}, {r.n_frames} frames, -j {args.jobs}): "
                f"{r.seconds_per_frame:.2f} s per frame [{stages}]"
            )
            warm = _warm_frame_seconds(r.out_dir / "hypotheses.h5")
            if warm:
                stages = ", ".join(f"{k} {1000 * v:.0f} ms" for k, v in warm.items())
                print(f"  frames 1+ (leaf cache warm): {sum(warm.values()):.2f} s per frame [{stages}]")


def _warm_frame_seconds(hypotheses: Path) -> dict[str, float]:
    """Mean seconds per stage over the frames after the first (whose leaf-DT cache starts cold)."""
    import json

    import h5py

    with h5py.File(hypotheses, "r") as h5:
        names = sorted(h5["frames"])[1:]
        rows = [json.loads(h5["frames"][n].attrs["timings"]) for n in names]
    keys = list(dict.fromkeys(k for r in rows for k in r))
    return {k: sum(r.get(k, 0.0) for r in rows) / len(rows) for k in keys} if rows else {}


if __name__ == "__main__":
    main()
