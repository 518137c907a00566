"""Exemplar-library build rates (docs/exemplar_tree.md) and the paper preset's extrapolated build.

Measures, on a sample of the standard preset's poses (configs/library/standard.toml):
rendering (contours only, contours + DT), the beam assignment of phase (b),
the sub-tree clustering of phase (c) and the top tree of phase (a); then
extrapolates the build time of the paper preset from its grid size.

    .venv/bin/python benchmarks/bench_library.py [--sample 20000] [--jobs 2] [--paper-poses 3.74e7]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _rate(fn, n: int, repeat: int = 1) -> float:
    fn()  # warm-up (JIT, caches)
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return n * repeat / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sample", type=int, default=20000, help="poses of the standard grid to time")
    ap.add_argument("--paper-poses", type=float, default=3.74e7, help="allowable poses of the paper grid")
    ap.add_argument("--paper-nstar", type=int, default=20000)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args()

    from mvpose.body.body_model import load_body_model
    from mvpose.library.appearance_clustering import cluster_levels
    from mvpose.library.exemplar_tree import beam_assign, build_top_tree, render_in_chunks
    from mvpose.library.exemplars import ExemplarRenderer, PoseArraySource
    from mvpose.library.library_config import load_library_config
    from mvpose.library.pose_grid import PoseGrid

    cfg = load_library_config(ROOT / "configs" / "library" / "standard.toml")
    model = load_body_model()
    t0 = time.perf_counter()
    grid = PoseGrid.build(cfg.grid, model)
    t_grid = time.perf_counter() - t0
    print(f"standard grid: {grid.n_poses} poses in {t_grid:.1f} s")
    renderer = ExemplarRenderer(model, cfg.exemplars)
    src = PoseArraySource(renderer, grid.poses, grid.n_poses)
    rng = np.random.default_rng(0)
    ids = np.sort(rng.choice(grid.n_poses, min(args.sample, grid.n_poses), replace=False))
    poses = grid.poses(ids)

    r_c = _rate(lambda: renderer.contours(poses), ids.size)
    r_e = _rate(lambda: renderer.exemplars(poses), ids.size)
    print(f"render, 1 thread: contours only {r_c:,.0f} /s, contours + DT {r_e:,.0f} /s")

    coarse = grid.coarse(cfg.tree.coarse_factor)
    cids = grid.encode_poses(coarse.poses(np.arange(coarse.n_poses)))
    cids = np.unique(cids[cids >= 0])
    if cids.size > cfg.tree.n_star:
        cids = cids[np.unique(np.linspace(0, cids.size - 1, cfg.tree.n_star).round().astype(np.int64))]
    ce = render_in_chunks(src, cids, 20000, args.jobs)
    t0 = time.perf_counter()
    _, top = build_top_tree(ce, cfg.tree)
    t_top = time.perf_counter() - t0
    print(f"top tree N* = {cids.size}: {t_top:.2f} s")

    qe = renderer.exemplars(poses)
    r_b = _rate(lambda: beam_assign(top, ce, qe, 8), ids.size)
    print(f"beam assignment (beam 8, |S_1| = {top.n_first}), 1 thread: {r_b:,.0f} /s")

    # phase (c) clustering: groups of ~n/N* members as in the build (pose-id neighbours stand in for a node)
    sub_sizes = [cfg.tree.branching ** (lev - cfg.tree.l_star) for lev in range(cfg.tree.levels, cfg.tree.l_star, -1)]

    def cluster_rate(per_node: int) -> float:
        n_nodes = max(1, ids.size // per_node)
        block = np.arange(n_nodes * per_node)
        ne = renderer.exemplars(grid.poses(np.minimum(block + ids[0], grid.n_poses - 1)))

        def run():
            for p in range(n_nodes):
                cluster_levels(ne, sub_sizes, block[p * per_node : (p + 1) * per_node], seed=p)

        return _rate(run, n_nodes * per_node)

    std_node = max(2, round(grid.n_poses / cids.size))
    paper_node = max(2, round(args.paper_poses / args.paper_nstar))
    r_s = cluster_rate(std_node)
    r_sp = cluster_rate(paper_node)
    print(
        f"sub-tree clustering (sizes {sub_sizes}), 1 thread: {r_s:,.0f} poses/s at {std_node} poses/node, "
        f"{r_sp:,.0f} poses/s at {paper_node} poses/node (paper)"
    )

    # beam comparisons per query: |S_1| + beam * B * (L* - 1)
    comps_std = top.n_first + 8 * cfg.tree.branching * (cfg.tree.l_star - 1)
    comps_paper = args.paper_nstar // cfg.tree.branching ** (cfg.tree.l_star - 1) + 8 * cfg.tree.branching * 2
    r_bp = r_b * comps_std / comps_paper
    eff = args.jobs * 0.85  # two threads on a shared 2-core machine
    for name, n, rb, rs in (("standard", grid.n_poses, r_b, r_s), ("paper", args.paper_poses, r_bp, r_sp)):
        per_pose = 2 / r_e + 1 / rb + 1 / rs  # render+DT twice (b, c), beam (b), clustering (c)
        t = n * per_pose / eff
        print(
            f"extrapolated {name} ({n:,.0f} poses): {per_pose * 1e6:.0f} us/pose/thread "
            f"(render {2e6 / r_e:.0f}, beam {1e6 / rb:.0f}, cluster {1e6 / rs:.0f}) -> {t / 60:.1f} min on "
            f"{args.jobs} threads (+ grid, top tree)"
        )
    n = args.paper_poses
    leaves = args.paper_nstar * cfg.tree.branching ** (cfg.tree.levels - cfg.tree.l_star)
    tree_bytes = n * (8 + 8 + 4) + leaves * 1.2 * (5 * 8 + 4 + 2 * 2 * 128)
    print(
        f"paper file estimate: {tree_bytes / 1e9:.2f} GB (per pose: leaf_pose_ids, leaf_of_pose int64, "
        f"pose_distance f32; per node: links + <=128 int16 contour points; + the grid, < 0.1 GB)"
    )


if __name__ == "__main__":
    main()
