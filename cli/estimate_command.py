"""``mvpose estimate``: 3D upper-body poses for every frame of a sequence folder."""

from __future__ import annotations

import time
from pathlib import Path

import click
from mvpose_cli.errors import user_errors
from mvpose_cli.progress import StepProgress


class FrameRange(click.ParamType):
    """``A:B`` (end exclusive), ``A:`` or ``:B``: a range of 0-based frame indices."""

    name = "A:B"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        text = str(value)
        if ":" not in text:
            self.fail(f"{text!r} is not a frame range; write A:B (end exclusive), A: or :B", param, ctx)
        a, b = text.split(":", 1)
        try:
            start = int(a) if a.strip() else 0
            stop = int(b) if b.strip() else None
        except ValueError:
            self.fail(f"{text!r}: frame numbers must be integers", param, ctx)
        if start < 0 or (stop is not None and stop <= start):
            self.fail(f"{text!r}: need 0 <= A < B", param, ctx)
        return (start, stop)


@click.command("estimate")
@click.option(
    "--seq",
    "seq_dir",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Sequence folder (calibration.toml, videos/ or images/, optional background/).",
)
@click.option(
    "--library",
    required=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Library file from `mvpose build-library` (trained with `mvpose train` for best results).",
)
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Results folder: poses.csv, poses.trc, poses.json, hypotheses.h5, run.json.",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Estimate configuration (default: the paper's values, configs/estimate/paper.toml).",
)
@click.option("--frames", type=FrameRange(), default=None, help="Frame range A:B (0-based, end exclusive).")
@click.option(
    "--detections-only",
    is_flag=True,
    default=True,
    show_default=True,
    help="Best single-frame pose per frame. (Temporal integration, §3.7, is not in this version.)",
)
@click.option("--resume", is_flag=True, help="Continue an interrupted run in OUT, keeping its finished frames.")
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Threads for the per-camera matching.",
)
@user_errors
def estimate_command(
    seq_dir: Path,
    library: Path,
    out_dir: Path,
    config_path: Path | None,
    frames: tuple[int, int | None] | None,
    detections_only: bool,
    resume: bool,
    jobs: int,
) -> None:
    """Recover the 3D upper-body pose in every frame of SEQ with the single-frame cascade (§3.3–3.6.3).

    Per frame: foreground and volume carving, hierarchical exemplar matching in
    each camera, pose selection (eq. 6), exemplar verification across cameras
    (eq. 8), rendering verification (eq. 9) and local optimisation (eqs. 10–15).
    Frames are written as they finish; --resume continues an interrupted run.

    \b
    Example:
      mvpose estimate --seq out/sim/smoke --library out/tiny.h5 --out out/est --frames 0:10
    """
    from mvpose.estimate.estimate_config import load_estimate_config
    from mvpose.estimate.run_estimate import estimate_sequence

    config = load_estimate_config(config_path)
    start = time.perf_counter()
    bar = StepProgress()
    try:
        report = estimate_sequence(
            seq_dir,
            library,
            out_dir,
            config=config,
            frames=frames,
            resume=resume,
            n_jobs=jobs,
            progress=lambda i, n, _r: bar("estimating", i, n),
        )
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    click.echo(
        f"{report.n_frames} frames ({report.resumed_frames} resumed), subject found in {report.n_found}; "
        f"{elapsed:.1f} s, {report.seconds_per_frame:.2f} s per frame -> {report.out_dir}"
    )
    click.echo("  per stage (s/frame): " + ", ".join(f"{k} {v:.3f}" for k, v in report.stage_seconds.items()))
