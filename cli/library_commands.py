"""``mvpose build-library``: the offline pose grid, exemplars and exemplar tree, into one HDF5 file."""

from __future__ import annotations

import time
from pathlib import Path

import click
from mvpose_cli.errors import user_errors
from mvpose_cli.progress import StepProgress


@click.command("build-library")
@click.option(
    "--config",
    "config_path",
    required=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Library preset: configs/library/tiny.toml (tests, seconds), standard.toml (real use) or "
    "paper.toml (Table 5 with the paper's tree sizes).",
)
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path), help="The HDF5 file to write.")
@click.option(
    "--tree",
    "tree_method",
    type=click.Choice(["hybrid", "kmeans"]),
    default=None,
    help="Override the tree construction: the appearance-based hybrid tree (Fig. 4) or the joint-angle "
    "k-means tree of §4.1.",
)
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=None, help="Worker threads (default: the preset's).")
@click.option(
    "--body",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Body model TOML (default: the generic model shipped with mvpose).",
)
@user_errors
def build_library_command(
    config_path: Path, out: Path, tree_method: str | None, jobs: int | None, body: Path | None
) -> None:
    """Build the 2D pose exemplar library (§3.4.1–3.4.2) into one HDF5 file.

    The allowable poses of the grid (Table 5, eq. 21, collision filtering) are
    rendered as orthographic silhouette exemplars and organised in the hybrid
    exemplar tree; the file holds the grid, the tree, the leaf look-up table and
    the provenance. The file appears only when the build is complete.

    \b
    Example:
      mvpose build-library --config configs/library/tiny.toml --out out/tiny.h5
    """
    import dataclasses

    from mvpose.body.body_model import load_body_model
    from mvpose.library.build import build_library
    from mvpose.library.library_config import load_library_config

    config = load_library_config(config_path)
    if tree_method is not None:
        config = dataclasses.replace(config, tree=dataclasses.replace(config.tree, method=tree_method))
    model = load_body_model(body)
    progress = StepProgress()
    start = time.perf_counter()
    try:
        report = build_library(config, out, model=model, n_jobs=jobs, progress=progress)
    finally:
        progress.close()
    elapsed = time.perf_counter() - start
    s = report.grid_stats
    click.echo(f"library {report.path} ({report.file_bytes / 1e6:.1f} MB) built in {elapsed:.1f} s")
    click.echo(
        f"  poses: Table 5 crossed {s.get('table5_raw', '?')}, after reading {s.get('raw', '?')}, "
        f"after eq. 21 {s.get('after_21', '?')}, after de-dup {s.get('after_dedup', '?')}, "
        f"after collisions {report.n_poses}"
    )
    click.echo(f"  tree ({config.tree.method}): N* = {report.n_coarse}, level sizes {report.level_sizes}")
    click.echo(
        f"  pose-to-leaf chamfer distance: mean {report.mean_leaf_distance_px:.2f} px, "
        f"max {report.max_leaf_distance_px:.2f} px at {config.exemplars.scale_px_per_m:g} px/m"
    )
    click.echo("  time: " + ", ".join(f"{k} {v:.1f} s" for k, v in report.seconds.items()))


@click.command("add-leaf-dts")
@click.option(
    "--library",
    "library_path",
    required=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="The library file to complete (rewritten in place, atomically).",
)
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=2, show_default=True, help="Rendering threads.")
@user_errors
def add_leaf_dts_command(library_path: Path, jobs: int) -> None:
    """Store the leaf exemplars' distance transforms in a library built without them.

    Pose selection (§3.5) reads each matched leaf's distance transform. A library
    built since they are stored ([build] store_leaf_dts, on in every preset) holds
    them all; an older one makes `mvpose estimate` render each leaf the first time
    a frame meets it (the same results, up to 0.5 s more in the first frames).
    This command renders them with the body model and exemplar settings the
    library records and adds them, without rebuilding the tree: seconds, where a
    rebuild takes minutes (hours for the paper preset). 9 KB per leaf.

    \b
    Example:
      mvpose add-leaf-dts --library out/real/lean.h5
    """
    from mvpose.library.leaf_distance_transforms import add_leaf_distance_transforms

    progress = StepProgress()
    start = time.perf_counter()
    before = library_path.stat().st_size
    try:
        added = add_leaf_distance_transforms(
            library_path, n_jobs=jobs, progress=lambda done, total: progress("leaf distance transforms", done, total)
        )
    finally:
        progress.close()
    if not added:
        click.echo(f"{library_path} already stores its leaf distance transforms; nothing to do")
        return
    after = library_path.stat().st_size
    click.echo(
        f"{library_path}: leaf distance transforms stored in {time.perf_counter() - start:.1f} s "
        f"({before / 1e6:.1f} -> {after / 1e6:.1f} MB)"
    )
