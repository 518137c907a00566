"""``mvpose triangulate-keypoints`` (the 2D-detection baseline), and the 2D-detection check of ``mvpose eval``."""

from __future__ import annotations

from pathlib import Path

import click
from mvpose_cli.errors import user_errors
from mvpose_cli.estimate_command import FrameRange

SKELETON_NAMES = ("BLAZEPOSE", "BODY_25", "COCO_17", "HALPE_26")


@click.command("triangulate-keypoints")
@click.option(
    "--seq",
    "seq_dir",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Sequence folder whose cameras the detections come from (calibration.toml, videos/ or images/).",
)
@click.option(
    "--keypoints2d",
    "keypoints_dir",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    metavar="DIR",
    help="2D detections in OpenPose's JSON layout: DIR/<camera>_json/<camera>_<frame>_keypoints.json.",
)
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    metavar="OUTDIR",
    help="Results folder: poses.csv (+ .trc, .json, .c3d), keypoints3d.csv, run.json.",
)
@click.option(
    "--min-confidence",
    type=click.FloatRange(0.0, 1.0),
    default=0.5,
    show_default=True,
    help="A detected joint is a view from this confidence on.",
)
@click.option(
    "--threshold-px",
    type=click.FloatRange(min=0.0, min_open=True),
    default=20.0,
    show_default=True,
    help="Largest reprojection error (decoded pixels) a triangulated joint may keep; views are dropped "
    "(worst subset first) until it holds, else the joint is rejected.",
)
@click.option("--min-views", type=click.IntRange(min=2), default=2, show_default=True, help="Fewest views per joint.")
@click.option(
    "--pick",
    type=click.Choice(["largest", "track"]),
    default="largest",
    show_default=True,
    help="The subject's person per camera and frame where several are detected: the largest and most "
    "confident, or the one nearest the previous frame's pick.",
)
@click.option(
    "--skeleton",
    type=click.Choice(SKELETON_NAMES, case_sensitive=False),
    default=None,
    help="The detector's keypoint layout  [default: told by the keypoint count].",
)
@click.option("--frames", type=FrameRange(), default=None, help="Frame range A:B (0-based, end exclusive).")
@user_errors
def triangulate_keypoints_command(
    seq_dir: Path,
    keypoints_dir: Path,
    out_dir: Path,
    min_confidence: float,
    threshold_px: float,
    min_views: int,
    pick: str,
    skeleton: str | None,
    frames: tuple[int, int | None] | None,
) -> None:
    """Triangulate per-camera 2D keypoint detections into 3D keypoints: a baseline results folder.

    Per frame, each shoulder, elbow, wrist, hip and face joint is triangulated
    from the cameras that detect it with enough confidence; a view that does
    not fit the others is dropped. The torso centre is the mean of the
    shoulders and hips, the head centre the midpoint of the ears. The folder
    can be scored with `mvpose eval --gt SEQDIR --pred OUTDIR` and drawn with
    `mvpose render`.

    \b
    Example:
      mvpose triangulate-keypoints --seq SEQDIR --keypoints2d SEQDIR/keypoints2d-blazepose --out out/triangulated
    """
    from mvpose.keypoints2d.triangulate import TriangulationSettings, run_triangulate_keypoints

    settings = TriangulationSettings(min_confidence, threshold_px, min_views, pick)
    run = run_triangulate_keypoints(seq_dir, keypoints_dir, out_dir, settings, skeleton=skeleton, frames=frames)
    for line in run.summary_lines():
        click.echo(line)
    click.echo(f"results written to {out_dir} ({len(run.files)} files, {run.seconds:.1f} s)")


def echo_keypoint_reprojection(
    preds: tuple[tuple[str | None, Path], ...],
    seq_dir: Path,
    keypoints_dir: Path,
    out_dir: Path | None,
    *,
    min_confidence: float,
    subject_height_m: float,
    plots: bool,
) -> None:
    """``mvpose eval --keypoints2d``: compare each --pred estimate with the detections and print the report."""
    from mvpose.evaluate.keypoint_reprojection import check_keypoint_reprojection

    labels = [label or (folder.name if len(preds) > 1 else "estimate") for label, folder in preds]
    for (_, folder), label in zip(preds, labels, strict=True):
        report = check_keypoint_reprojection(
            seq_dir,
            keypoints_dir,
            folder,
            label=label,
            min_confidence=min_confidence,
            subject_height_m=subject_height_m,
            out_dir=out_dir,
            plots=plots,
        )
        for line in report.text_lines():
            click.echo(line)
        if report.files:
            click.echo(f"  written: {', '.join(str(p) for p in report.files)}")
