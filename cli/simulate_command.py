"""``mvpose simulate``: write synthetic multi-view sequences with exact ground truth."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import click
from mvpose_cli.errors import user_errors


@click.command("simulate")
@click.option(
    "--config",
    "config_path",
    required=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Simulation preset, e.g. configs/sim/smoke.toml (one short sequence) or "
    "configs/sim/platform12.toml (the 12-sequence benchmark).",
)
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Output folder; one sequence folder per sequence is written under it.",
)
@click.option(
    "--motion-bvh",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    default=None,
    help="Folder of BVH motion-capture takes to animate the subjects (its benchmark split); "
    "procedural motion when omitted.",
)
@click.option("--images", is_flag=True, help="Write PNG frames (images/<camera>/) instead of MP4 videos.")
@click.option("--preview", is_flag=True, help="Also write preview.png, a contact sheet of a few frames per camera.")
@click.option("--overwrite", is_flag=True, help="Rewrite sequences that already exist (default: skip them).")
@click.option("--seed", type=click.IntRange(min=0), default=None, help="Override the preset's seed.")
@click.option(
    "--frame-rate",
    type=click.FloatRange(min=1.0, max=240.0),
    default=None,
    help="Override the preset's frame rate (Hz).",
)
@click.option("--only", multiple=True, help="Write only the named sequence(s) of the preset.")
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Sequences rendered in parallel (processes).",
)
@user_errors
def simulate_command(
    config_path: Path,
    out_dir: Path,
    motion_bvh: Path | None,
    images: bool,
    preview: bool,
    overwrite: bool,
    seed: int | None,
    frame_rate: float | None,
    only: tuple[str, ...],
    jobs: int,
) -> None:
    """Render synthetic sequences of a person on a busy platform, seen by calibrated cameras.

    Each sequence folder holds calibration.toml, videos/<camera>.mp4 (or
    images/), background/<camera>.png plates, groundtruth.csv (π, root and the
    eight keypoints per frame and person) and sequence.toml (seed, settings,
    motion sources). With `[keypoints2d] write = true` in the preset, also
    keypoints2d/<camera>_json/: synthetic 2D detections (the ground truth
    projected with noise, misses and left/right swaps) in OpenPose's layout.
    Finished sequences are skipped on a rerun, so an interrupted run
    continues where it stopped.

    \b
    Examples:
      mvpose simulate --config configs/sim/smoke.toml --out out/sim --preview
      mvpose simulate --config configs/sim/platform12.toml --out out/platform12 -j 2 \\
          --motion-bvh BVHDIR
    """
    from mvpose.errors import ConfigError
    from mvpose.simulate.sim_config import load_simulation_config
    from mvpose.simulate.simulator import simulate

    config = load_simulation_config(config_path)
    changes = {k: v for k, v in (("seed", seed), ("frame_rate", frame_rate)) if v is not None}
    if only:
        names = [s.name for s in config.sequences]
        missing = [n for n in only if n not in names]
        if missing:
            raise ConfigError(
                f"--only: no sequence named {', '.join(missing)} in {config_path}; it has: {', '.join(names)}"
            )
    config = dataclasses.replace(config, **changes)
    chosen = [s for s in config.sequences if not only or s.name in only]
    total = sum(max(1, round(s.duration_s * config.frame_rate)) for s in chosen)
    start = time.perf_counter()
    done: dict[str, int] = {}
    with click.progressbar(
        length=total,
        label=f"simulating {len(chosen)} sequence(s)",
        show_eta=True,
        show_pos=True,
        file=sys.stderr,
    ) as bar:

        def progress(name: str, frames: int, n: int) -> None:
            bar.update(frames - done.get(name, 0))
            done[name] = frames

        summaries = simulate(
            config,
            out_dir,
            motion_bvh=motion_bvh,
            images=images,
            preview=preview,
            overwrite=overwrite,
            n_jobs=jobs,
            progress=progress,
            only=only or None,
        )
    elapsed = time.perf_counter() - start
    for s in summaries:
        if s.skipped:
            click.echo(f"{s.name}: already written, skipped ({s.path}; use --overwrite to redo it)")
        else:
            extra = f", preview {s.preview}" if s.preview else ""
            click.echo(
                f"{s.name}: {s.n_frames} frames, {s.n_persons} person(s), actor deviation "
                f"{s.actor_deviation_cm:.1f} cm, {s.seconds:.1f} s -> {s.path}{extra}"
            )
    n = sum(s.n_frames for s in summaries if not s.skipped)
    if n:
        click.echo(f"wrote {n} frames in {elapsed:.1f} s ({1000 * elapsed / n:.0f} ms per multi-view frame)")
