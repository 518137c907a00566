"""``mvpose build-library``: pose grid → exemplars → exemplar tree → one HDF5 library file (§3.4.1–3.4.2).

Steps, each timed and reported through ``progress(step, done, total)``:

1. the allowable pose grid H (Table 5, eq. 21, collisions; :mod:`mvpose.library.pose_grid`);
2. the N* exemplars of the coarser grid (``tree.coarse_factor``);
3. the exemplar tree: hybrid (Fig. 4, appearance-based) or the joint-angle
   k-means comparison tree of §4.1 (``tree.method``);
4. the leaf prototypes' distance transforms, for pose selection (``[build] store_leaf_dts``,
   :mod:`mvpose.library.leaf_distance_transforms`);
5. the library file (:mod:`mvpose.library.library_file`) with the grid, the tree,
   the §3.6.1 look-up table (``leaf_of_pose``: any grid pose → its leaf
   exemplar; a pose seen from another camera is the same pose with ψt shifted,
   :meth:`PoseGrid.with_psi_t_shift`, so one table serves every camera pair)
   and provenance (merged configuration, body model, versions, hashes).

The hybrid tree's long phases run in chunks saved as they finish in a
:class:`~mvpose.library.chunk_store.ChunkStore` beside the output,
``<out>.build/`` (keyed by :func:`library_identity` and the chunk size): the
top tree, the assignment of each chunk of pose ids and the sub-trees of each
group of S_{L*} nodes.  A build interrupted (Ctrl-C, a killed process) and
rerun with the same configuration redoes only the missing chunks and writes
the same library (same arrays, same content hash); the store is removed once
the file is written.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpose import __version__
from mvpose.body.body_model import BodyModel, load_body_model
from mvpose.errors import LibraryError
from mvpose.library.library_config import LibraryConfig
from mvpose.library.library_file import FORMAT_VERSION, LibraryFile, fingerprint, write_library

Progress = Callable[[str, int, int], None]


def library_identity(config: LibraryConfig, model: BodyModel) -> str:
    """Fingerprint of what a library contains: its grid/exemplar/tree configuration and the body model."""
    return fingerprint({"config": config.identity(), "body": model.fingerprint(), "format": FORMAT_VERSION})


@dataclass
class BuildReport:
    """What a build produced, with its figures."""

    path: Path
    n_poses: int
    n_coarse: int
    level_sizes: list[int]
    seconds: dict[str, float] = field(default_factory=dict)
    grid_stats: dict = field(default_factory=dict)
    file_bytes: int = 0
    mean_leaf_distance_px: float = float("nan")
    max_leaf_distance_px: float = float("nan")


def build_library(
    config: LibraryConfig,
    out: str | Path,
    *,
    model: BodyModel | None = None,
    n_jobs: int | None = None,
    progress: Progress | None = None,
) -> BuildReport:
    """Build the library described by ``config`` into the HDF5 file ``out``."""
    from mvpose.library.chunk_store import ChunkStore
    from mvpose.library.exemplar_tree import build_hybrid_tree
    from mvpose.library.exemplars import ExemplarRenderer, PoseArraySource
    from mvpose.library.pose_grid import PoseGrid

    out = Path(out)
    model = model or load_body_model()
    jobs = config.build.n_jobs if n_jobs is None else n_jobs
    seconds: dict[str, float] = {}

    def step(name: str, done: int, total: int) -> None:
        if progress is not None:
            progress(name, done, total)

    t0 = time.perf_counter()
    step("pose grid", 0, 1)
    grid = PoseGrid.build(config.grid, model)
    if grid.n_poses == 0:
        raise LibraryError("the pose grid has no allowable pose: widen the [grid] ranges or relax the filters")
    seconds["grid"] = time.perf_counter() - t0
    step("pose grid", 1, 1)

    t0 = time.perf_counter()
    coarse = grid.coarse(config.tree.coarse_factor)
    coarse_ids = grid.encode_poses(coarse.poses(np.arange(coarse.n_poses)))
    coarse_ids = np.unique(coarse_ids[coarse_ids >= 0])
    if coarse_ids.size > config.tree.n_star:
        # N* is the most exemplars the quadratic grouping can handle (§3.4.2): thin the coarse grid evenly.
        keep = np.linspace(0, coarse_ids.size - 1, config.tree.n_star).round().astype(np.int64)
        coarse_ids = coarse_ids[np.unique(keep)]
    if coarse_ids.size < 2:
        raise LibraryError(
            f"the coarse grid (tree.coarse_factor = {config.tree.coarse_factor}) has {coarse_ids.size} allowable "
            "pose(s); lower tree.coarse_factor"
        )
    renderer = ExemplarRenderer(model, config.exemplars)
    source = PoseArraySource(renderer, grid.poses, grid.n_poses)
    tree_cfg = config.tree
    store = None
    if tree_cfg.method == "hybrid":
        key = fingerprint({"library": library_identity(config, model), "chunk_size": config.build.chunk_size})
        store = ChunkStore(out.with_name(out.name + ".build"), key)
        tree = build_hybrid_tree(
            source,
            coarse_ids,
            tree_cfg,
            chunk_size=config.build.chunk_size,
            n_jobs=jobs,
            progress=step,
            store=store,
        )
    else:
        from mvpose.library.angle_kmeans_tree import build_kmeans_tree, kmeans_level_sizes

        sizes = kmeans_level_sizes(tree_cfg, n_star=coarse_ids.size)
        step("exemplar tree (k-means)", 0, 1)
        tree = build_kmeans_tree(
            source, sizes[: tree_cfg.levels], seed=tree_cfg.seed, chunk_size=config.build.chunk_size, n_jobs=jobs
        )
        step("exemplar tree (k-means)", 1, 1)
    seconds["tree"] = time.perf_counter() - t0

    grid_arrays, grid_meta = grid.to_arrays()
    tree_arrays = tree.to_arrays()
    sections = {"grid": grid_arrays, "tree": tree_arrays}
    if config.build.store_leaf_dts:
        from mvpose.library.leaf_distance_transforms import SECTION, render_leaf_distance_transforms

        t0 = time.perf_counter()

        def leaf_step(done: int, total: int) -> None:
            step("leaf distance transforms", done, total)

        sections[SECTION] = render_leaf_distance_transforms(renderer, grid, tree, n_jobs=jobs, progress=leaf_step)
        seconds["leaf_dts"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    step("writing", 0, 1)
    write_library(
        out,
        sections,
        config=config.to_dict(),
        body=model.to_dict(),
        body_fingerprint=model.fingerprint(),
        identity_fingerprint=library_identity(config, model),
        extra_attrs={"grid_meta": grid_meta, "grid_stats": grid.stats, "n_coarse": int(coarse_ids.size)},
    )
    if store is not None:
        store.remove()
    step("writing", 1, 1)
    seconds["write"] = time.perf_counter() - t0
    dist = np.asarray(tree_arrays.get("pose_distance", np.array([np.nan])), dtype=np.float64)
    return BuildReport(
        path=out,
        n_poses=int(grid.n_poses),
        n_coarse=int(coarse_ids.size),
        level_sizes=[int(s) for s in tree.level_sizes],
        seconds=seconds,
        grid_stats=dict(grid.stats),
        file_bytes=out.stat().st_size,
        mean_leaf_distance_px=float(np.nanmean(dist)) if dist.size else float("nan"),
        max_leaf_distance_px=float(np.nanmax(dist)) if dist.size else float("nan"),
    )


def open_library(path: str | Path, *, model: BodyModel | None = None, verify: bool | None = None) -> LibraryFile:
    """Open a library built for ``model`` (the generic body when None); refuses one built for another body.

    ``verify``: the content-hash check of :meth:`LibraryFile.open` (None: once per file).
    """
    model = model or load_body_model()
    lib = LibraryFile.open(path, body_fingerprint=model.fingerprint(), verify=verify)
    return lib


def library_summary(lib: LibraryFile) -> dict:
    """Counts and provenance of an opened library, for reports."""
    cfg = lib.config
    stats = json.loads(lib.attrs.get("grid_stats", "{}"))
    return {
        "path": str(lib.path),
        "name": cfg.get("name"),
        "mvpose_version": lib.attrs.get("mvpose_version"),
        "built_by": __version__,
        "grid_stats": stats,
        "sections": lib.sections(),
    }
