"""Time per frame of the sliding-window List Viterbi solve (§3.7) at the paper's sizes and at a small preset.

Each frame pushes N hypotheses into a :class:`SlidingListViterbi` of window T and asks for the K best paths
(paper: K_traj = 500, T = 50, ~800-1200 hypotheses per frame).  The synthetic trellis mimics the real one: each
hypothesis is a torso position scattered around a person walking at 1.5 m/s (20 Hz), its observation
log-likelihood falls with the distance to the person, and the transition log-likelihood is a 3D Gaussian of the
displacement (σ = 10 cm), -inf beyond a 0.5 m gate.  ``--random`` uses i.i.d. normal terms instead (a stress case
with no temporal structure).  Times are for steady state (window full), after a warm-up that loads the kernels.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mvpose.temporal.list_viterbi import SlidingListViterbi

PRESETS = {"small": (100, 50, 20), "paper-800": (800, 500, 50), "paper-1200": (1200, 500, 50)}


def synthetic_frames(n: int, n_frames: int, seed: int, random: bool):
    """Yield (obs_ll (n,), trans_ll (n_prev, n) float32 or None) for n_frames frames."""
    rng = np.random.default_rng(seed)
    prev = None
    for t in range(n_frames):
        if random:
            obs = rng.normal(size=n)
            tr = None if t == 0 else rng.normal(size=(n, n)).astype(np.float32)
        else:
            person = np.array([1.5 / 20.0 * t, 0.0, 1.0])
            pos = person + rng.normal(scale=0.3, size=(n, 3))
            obs = -0.5 * (np.linalg.norm(pos - person, axis=1) / 0.2) ** 2 + rng.normal(scale=0.5, size=n)
            tr = None
            if prev is not None:
                d2 = ((prev[:, None, :] - pos[None, :, :]) ** 2).sum(-1)
                tr = (-0.5 * d2 / 0.1**2 - 3.0 * np.log(0.1 * np.sqrt(2.0 * np.pi))).astype(np.float32)
                tr[d2 > 0.5**2] = -np.inf
            prev = pos
        yield obs, tr


def time_preset(name: str, method: str, random: bool, measured: int, trans_dtype, threaded: bool) -> str:
    n, k, window = PRESETS[name]
    lva = SlidingListViterbi(window, k, method=method, trans_dtype=trans_dtype, threaded=threaded)
    frames = list(synthetic_frames(n, window + measured, seed=0, random=random))
    for obs, tr in frames[:window]:
        lva.push(obs, tr)
    times = []
    for obs, tr in frames[window:]:
        start = time.perf_counter()
        paths = lva.push(obs, tr)
        times.append(time.perf_counter() - start)
    kind = "random" if random else "structured"
    mb = window * n * n * np.dtype(trans_dtype).itemsize / 2**20
    storage = f"{'threaded, ' if threaded else ''}{np.dtype(trans_dtype).name} matrices, {mb:.0f} MB"
    return (
        f"sliding LVA {name} (N={n}, K={k}, T={window}, {kind}, {method}, {storage}): "
        f"{1000 * np.median(times):.1f} ms per frame (median of {measured}, max {1000 * max(times):.1f} ms), "
        f"{paths.n_paths} paths"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--presets", nargs="+", default=list(PRESETS), choices=list(PRESETS))
    ap.add_argument("--methods", nargs="+", default=["lazy"], choices=["lazy", "parallel"])
    ap.add_argument("--random", action="store_true", help="i.i.d. normal terms instead of the structured trellis")
    ap.add_argument("--frames", type=int, default=5, help="frames timed after the window fills")
    ap.add_argument("--float32", action="store_true", help="keep the window's transition matrices in float32")
    ap.add_argument("--threaded", action="store_true", help="extend the forward passes with numba threads")
    args = ap.parse_args()
    # Warm-up: compile / load the kernels.
    for method in args.methods:
        lva = SlidingListViterbi(3, 4, method=method)
        for obs, tr in synthetic_frames(8, 4, seed=1, random=args.random):
            lva.push(obs, tr)
    for name in args.presets:
        for method in args.methods:
            dtype = np.float32 if args.float32 else np.float64
            print(time_preset(name, method, args.random, args.frames, dtype, args.threaded), flush=True)


if __name__ == "__main__":
    main()
