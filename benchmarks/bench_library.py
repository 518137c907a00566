"""Exemplar-library build rates (docs/exemplar_tree.md) and the extrapolated build time of a preset.

Measured on the preset's own grid and top tree (configs/library/<preset>.toml):
rendering (contours only, contours + DT), the beam assignment of phase (b) on
runs of consecutive pose ids (a build's chunks are runs of consecutive ids),
the sub-tree clustering of phase (c) on groups of the preset's mean S_L* node
size, and the top tree of phase (a).  Then: µs per pose per thread and the
build time on ``--jobs`` threads.  The paper preset's top tree takes about a
minute; everything else a few seconds.

    .venv/bin/python benchmarks/bench_library.py [--preset standard|paper] [--sample 6000] [--jobs 2]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="standard", help="a configs/library preset: standard (default) or paper")
    ap.add_argument("--sample", type=int, default=6000, help="poses to time (in runs of consecutive ids)")
    ap.add_argument("--jobs", type=int, default=2, help="threads the extrapolation assumes")
    args = ap.parse_args()

    from mvpose.body.body_model import load_body_model
    from mvpose.library.appearance_clustering import cluster_levels
    from mvpose.library.exemplar_tree import beam_assign, build_top_tree, render_in_chunks
    from mvpose.library.exemplars import ExemplarRenderer, PoseArraySource
    from mvpose.library.library_config import load_library_config
    from mvpose.library.pose_grid import PoseGrid

    cfg = load_library_config(ROOT / "configs" / "library" / f"{args.preset}.toml")
    model = load_body_model()
    t0 = time.perf_counter()
    grid = PoseGrid.build(cfg.grid, model)
    t_grid = time.perf_counter() - t0
    print(f"{args.preset} grid: {grid.n_poses:,} poses in {t_grid:.1f} s")
    renderer = ExemplarRenderer(model, cfg.exemplars)
    src = PoseArraySource(renderer, grid.poses, grid.n_poses)
    rng = np.random.default_rng(0)
    run = 1500
    n_runs = max(1, args.sample // run)
    starts = rng.choice(max(1, grid.n_poses - run), n_runs, replace=False)
    ids = np.unique(np.concatenate([np.arange(s, min(s + run, grid.n_poses)) for s in starts]))
    poses = grid.poses(ids)

    renderer.exemplars(poses[:8])  # JIT / cache load
    renderer.contours(poses[:8])
    us_c = _seconds(lambda: renderer.contours(poses)) / ids.size * 1e6
    us_e = _seconds(lambda: renderer.exemplars(poses)) / ids.size * 1e6
    print(f"render, 1 thread: contours only {us_c:.0f} us, contours + DT {us_e:.0f} us per exemplar")

    coarse = grid.coarse(cfg.tree.coarse_factor)
    cids = grid.encode_poses(coarse.poses(np.arange(coarse.n_poses)))
    cids = np.unique(cids[cids >= 0])
    if cids.size > cfg.tree.n_star:
        cids = cids[np.unique(np.linspace(0, cids.size - 1, cfg.tree.n_star).round().astype(np.int64))]
    ce = render_in_chunks(src, cids, 20000, args.jobs)
    t0 = time.perf_counter()
    _, top = build_top_tree(ce, cfg.tree)
    t_top = time.perf_counter() - t0
    print(f"top tree N* = {cids.size:,} (|S_1| = {top.n_first}): {t_top:.1f} s")

    qe = src.render(ids)
    beam_assign(top, ce, qe.subset(np.arange(8)), 8)
    us_b = _seconds(lambda: beam_assign(top, ce, qe, 8)) / ids.size * 1e6
    print(f"beam assignment (beam 8), 1 thread: {us_b:.0f} us per exemplar")

    # phase (c): groups of the mean S_L* node size; consecutive ids stand in for a node's members
    sub_sizes = [cfg.tree.branching ** (lev - cfg.tree.l_star) for lev in range(cfg.tree.levels, cfg.tree.l_star, -1)]
    per_node = max(2, round(grid.n_poses / cids.size))
    n_nodes = max(1, min(4, args.sample // per_node))
    node_starts = rng.choice(max(1, grid.n_poses - per_node), n_nodes, replace=False)
    groups = [src.render(np.arange(s, min(s + per_node, grid.n_poses))) for s in node_starts]
    cluster_levels(groups[0], sub_sizes, np.arange(min(64, len(groups[0]))), seed=0)  # JIT / cache load
    t_c = sum(_seconds(lambda ex=ex, p=p: cluster_levels(ex, sub_sizes, None, seed=p)) for p, ex in enumerate(groups))
    us_s = t_c / sum(len(ex) for ex in groups) * 1e6
    print(f"sub-tree clustering (sizes {sub_sizes}, {per_node} poses per node), 1 thread: {us_s:.0f} us per pose")

    per_pose = 2 * us_e + us_b + us_s  # render + DT in (b) and again in (c), beam (b), clustering (c)
    eff = 0.9  # two nogil threads on two cores: the paper build reached 0.98 in phase (b), 190 % CPU overall
    t = grid.n_poses * per_pose * 1e-6 / (args.jobs * eff) + t_top + t_grid
    print(
        f"extrapolated {args.preset} build ({grid.n_poses:,} poses): {per_pose:.0f} us/pose/thread "
        f"(render+DT 2 x {us_e:.0f}, beam {us_b:.0f}, clustering {us_s:.0f}) -> {t / 60:.1f} min on "
        f"{args.jobs} threads, top tree and grid included"
    )


if __name__ == "__main__":
    main()
