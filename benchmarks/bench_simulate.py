"""Time per multi-view frame of ``mvpose simulate`` (3 cameras, 640x480, all effects on)."""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

from mvpose.simulate.sim_config import load_simulation_config
from mvpose.simulate.simulator import simulate

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    cfg = load_simulation_config(ROOT / "configs" / "sim" / "platform12.toml")
    with tempfile.TemporaryDirectory() as tmp:
        warm = dataclasses.replace(cfg, sequences=(dataclasses.replace(cfg.sequences[0], duration_s=0.2),))
        simulate(warm, Path(tmp) / "warm")  # compile / load the kernels
        for spec in (cfg.sequences[0], cfg.sequences[11]):
            one = dataclasses.replace(cfg, sequences=(dataclasses.replace(spec, duration_s=3.0),))
            start = time.perf_counter()
            (s,) = simulate(one, Path(tmp) / "run")
            dt = time.perf_counter() - start
            print(
                f"simulate {spec.name} ({s.n_persons} person(s)): {1000 * dt / s.n_frames:.1f} ms per "
                f"3-camera frame ({s.n_frames} frames, one process)"
            )


if __name__ == "__main__":
    main()
