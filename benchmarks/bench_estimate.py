"""Time per frame and per stage of ``mvpose estimate`` (the paper's Table 4 breakdown) on a simulated sequence.

Builds the tiny library and simulates the smoke sequence in a temporary folder, then runs the
whole estimate with the fast and the paper presets.  Pass ``--library LIB.h5 --seq DIR [DIR ...]`` to
time another library or sequences, and ``--presets`` for other presets (names under configs/estimate/ or
TOML paths).  With several sequences it also prints the mean over all their frames after the first (the
figure that counts: the time per frame varies with the motion, see docs/estimate_speed.md).  The
platform-12 figures of docs/estimate_speed.md come from

    python benchmarks/bench_estimate.py --library STANDARD.h5 --seq P12/seq01-gestures --frames 6
    python benchmarks/bench_estimate.py --library STANDARD.h5 --frames 30 \
        --seq P12/seq01-gestures P12/seq04-reach-point P12/seq05-turn-raise \
              P12/seq06-mixed P12/seq08-walking P12/seq10-mixed
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")  # as the mvpose command sets it (cli/__init__.py)

import argparse
import tempfile
from pathlib import Path

from mvpose.estimate.estimate_config import load_estimate_config
from mvpose.estimate.run_estimate import estimate_sequence

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--library", type=Path, default=None)
    ap.add_argument("--seq", type=Path, nargs="+", default=None, help="sequence folders (default: a smoke sequence)")
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--presets", nargs="+", default=["fast", "paper"], help="preset names or TOML files")
    ap.add_argument("-j", "--jobs", type=int, default=2, help="threads, as `mvpose estimate -j` (default 2)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lib, seqs = args.library, args.seq
        if lib is None:
            from mvpose.library.build import build_library
            from mvpose.library.library_config import load_library_config

            lib = build_library(load_library_config(ROOT / "configs/library/tiny.toml"), tmp / "tiny.h5").path
        if seqs is None:
            from mvpose.simulate.sim_config import load_simulation_config
            from mvpose.simulate.simulator import simulate

            (s,) = simulate(load_simulation_config(ROOT / "configs/sim/smoke.toml"), tmp / "sim")
            seqs = [s.path]
        # Warm-up: compile / load the kernels.
        estimate_sequence(
            seqs[0],
            lib,
            tmp / "warm",
            config=load_estimate_config(ROOT / "configs/estimate/fast.toml"),
            frames=(0, 1),
            n_jobs=args.jobs,
        )
        for i, preset in enumerate(args.presets):
            path = Path(preset) if preset.endswith(".toml") else ROOT / f"configs/estimate/{preset}.toml"
            config = load_estimate_config(path)
            rows = []
            for j, seq in enumerate(seqs):
                r = estimate_sequence(
                    seq, lib, tmp / f"run{i}_{j}", config=config, frames=(0, args.frames), n_jobs=args.jobs
                )
                stages = ", ".join(f"{k} {1000 * v:.0f} ms" for k, v in r.stage_seconds.items())
                print(
                    f"estimate ({preset} preset, {Path(lib).name}, {Path(seq).name}, {r.n_frames} frames, "
                    f"-j {args.jobs}): {r.wall_seconds_per_frame:.2f} s per frame (wall), stages "
                    f"{r.seconds_per_frame:.2f} s [{stages}]"
                )
                warm = _warm_frame_rows(r.out_dir / "hypotheses.h5")
                rows += warm
                if warm:
                    _print_mean("  frames 1+ (caches warm)", warm)
            if len(seqs) > 1 and rows:
                _print_mean(f"all {len(seqs)} sequences, frames 1+ ({len(rows)} frames)", rows)


def _print_mean(label: str, rows: list[tuple[float, dict[str, float]]]) -> None:
    """Wall time per frame (mean, median, 90th percentile) and the mean of each stage's time.

    With -j > 1 the next frame is prepared ahead (mvpose.estimate.frames_ahead): its stages overlap this
    frame's, and the stage times add up to more than the wall time."""
    import numpy as np

    walls = np.array([w for w, _ in rows])
    keys = list(dict.fromkeys(k for _, r in rows for k in r))
    mean = {k: sum(r.get(k, 0.0) for _, r in rows) / len(rows) for k in keys}
    stages = ", ".join(f"{k} {1000 * v:.0f} ms" for k, v in mean.items())
    print(
        f"{label}: {walls.mean():.2f} s per frame (wall; median {np.median(walls):.2f}, 90th percentile "
        f"{np.percentile(walls, 90):.2f}), stages {sum(mean.values()):.2f} s [{stages}]"
    )


def _warm_frame_rows(hypotheses: Path) -> list[tuple[float, dict[str, float]]]:
    """(wall seconds, seconds per stage) of each frame after the first.

    The first frame fills the caches (and, with a library that stores no leaf DTs, renders its leaves).
    """
    import json

    import h5py

    with h5py.File(hypotheses, "r") as h5:
        frames = [h5["frames"][n] for n in sorted(h5["frames"])[1:]]
        return [(float(g.attrs["wall_seconds"]), json.loads(g.attrs["timings"])) for g in frames]


if __name__ == "__main__":
    main()
