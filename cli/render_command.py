"""``mvpose render``: draw a results folder over its sequence (overlay video, PNG frames, trajectory plot)."""

from __future__ import annotations

from pathlib import Path

import click
from mvpose_cli.errors import user_errors
from mvpose_cli.estimate_command import FrameRange
from mvpose_cli.progress import StepProgress


@click.command("render")
@click.option(
    "--seq",
    "seq_dir",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Sequence folder the poses were estimated on (calibration.toml, videos/ or images/).",
)
@click.option(
    "--results",
    "results_dir",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Results folder of `mvpose estimate` (poses.csv, run.json).",
)
@click.option(
    "--poses",
    default="poses.csv",
    show_default=True,
    metavar="FILE",
    help="Pose table to draw: a file in the results folder (poses.csv = the best whole trajectory, "
    "poses_online.csv = the on-line estimate per frame, "
    "poses_single_frame.csv = the best single-frame hypothesis) or any path (e.g. SEQ/groundtruth.csv).",
)
@click.option(
    "--frames",
    type=FrameRange(),
    default=None,
    help="Frame range A:B (0-based, end exclusive; default: the frames the pose table covers, with --stages "
    "those hypotheses.h5 holds).",
)
@click.option(
    "--height",
    type=click.IntRange(min=16, max=4320),
    default=None,
    metavar="PX",
    help="Height of each camera view  [default: 540, with --stages 300, or the images' height when smaller].",
)
@click.option("--png", is_flag=True, help="Also write every frame as a PNG into OUT/overlay_frames/.")
@click.option(
    "--png-every",
    type=click.IntRange(min=1),
    default=None,
    metavar="N",
    help="Also write every N-th frame (from the first rendered) as a PNG into OUT/overlay_frames/ "
    "(with --stages: draw every N-th frame; default every frame).",
)
@click.option("--no-video", is_flag=True, help="Do not write overlay.mp4 (with --png: only the PNG frames).")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Where to write overlay.mp4, overlay_frames/ and trajectories.png, or stages/  [default: the results folder].",
)
@click.option(
    "--body",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Body-model TOML the poses were estimated with, for the silhouettes (default: RESULTS/body.toml when "
    "the run wrote one, else the generic body).",
)
@click.option(
    "--stages",
    is_flag=True,
    help="Instead of the overlay, draw what each stage saw into OUT/stages/frame_NNNNNN.png: per camera the "
    "foreground mask, the cleaned subject mask, the carved blobs, and the best hypotheses of exemplar "
    "verification, rendering verification and local optimisation (hypotheses.h5) as skeletons.",
)
@click.option(
    "--library",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="With --stages: the library of the estimate, for its scale (default: the one run.json names).",
)
@click.option(
    "--top",
    type=click.IntRange(min=1, max=3),
    default=3,
    show_default=True,
    help="With --stages: how many of each stage's best hypotheses to draw.",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="With --stages: threads for the cameras of the pre-processing (the same pictures).",
)
@user_errors
def render_command(
    seq_dir: Path,
    results_dir: Path,
    poses: str,
    frames: tuple[int, int | None] | None,
    height: int | None,
    png: bool,
    png_every: int | None,
    no_video: bool,
    out_dir: Path | None,
    body: Path | None,
    stages: bool,
    library: Path | None,
    top: int,
    jobs: int,
) -> None:
    """Draw the estimated poses of RESULTS over the camera views of SEQ, to check at a glance that it worked.

    The overlay shows every camera side by side, each with the body model in the
    estimated pose: its silhouette (light fill and outline, green) and its keypoint
    skeleton (Head, Neck, shoulders, elbows, wrists, torso centre; the subject's
    left side blue, right side orange, centre yellow). The header gives the frame
    number, the time and the log-likelihood of the estimate with its source
    (detection or prediction), or "no estimate" in red. A model that sits on the
    person in every view means the estimate is right; one that sits on the person
    in one view but beside it in the others means a wrong depth or a wrong pose.

    \b
    Writes into OUT (default: RESULTS):
      overlay.mp4        the overlay video at the sequence's frame rate (mp4v)
      overlay_frames/    frame_NNNNNN.png, with --png or --png-every N
      trajectories.png   the keypoint trajectories in 3D (world metres, up axis vertical)

    With --stages it draws instead, per frame, what each stage of the cascade saw
    (OUT/stages/frame_NNNNNN.png, a row per camera): the foreground mask, the
    cleaned subject mask, the carved blobs, and the best hypotheses of each
    stage as skeletons (1st green, 2nd magenta, 3rd white bones), so that one
    sees which stage went wrong. The pre-processing runs again from the
    estimate's first frame up to the last frame drawn.

    \b
    Examples:
      mvpose render --seq out/sim/smoke --results out/est
      mvpose render --seq SEQ --results OUT --poses poses_online.csv --frames 0:50 --png-every 10
      mvpose render --seq SEQ --results OUT --poses SEQ/groundtruth.csv --out OUT/gt --height 360
      mvpose render --seq SEQ --results OUT --stages --frames 40:60 --png-every 5
    """
    from mvpose.visualise.render_results import render_results

    if stages:
        _render_stages(seq_dir, results_dir, out_dir, frames, height, png, png_every, no_video, poses, library,
                       top, jobs, body)  # fmt: skip
        return
    if library is not None or top != 3 or jobs != 1:
        raise click.UsageError("--library, --top and --jobs go with --stages")
    if png and png_every is not None and png_every != 1:
        raise click.UsageError("give either --png (every frame) or --png-every N, not both")
    every = png_every if png_every is not None else (1 if png else None)
    if no_video and every is None:
        raise click.UsageError("--no-video needs --png or --png-every N, else there are only the trajectories")
    bar = StepProgress()
    try:
        report = render_results(
            seq_dir,
            results_dir,
            out_dir=out_dir,
            poses=poses,
            frames=frames,
            height=height,
            video=not no_video,
            png_every=every,
            body=body,
            progress=lambda done, total: bar("rendering", done, total),
        )
    finally:
        bar.close()
    width, frame_height = report.size
    click.echo(
        f"rendered frames {report.frames.start}:{report.frames.stop} ({report.n_frames} frames, "
        f"{report.n_estimated} with an estimate from {report.poses_path.name}) at {width}x{frame_height} px"
    )
    if report.video is not None:
        click.echo(f"  video       {report.video}")
    if report.png_files:
        click.echo(f"  PNG frames  {report.png_dir}/ ({len(report.png_files)} files)")
    if report.trajectory_plot is not None:
        click.echo(f"  3D plot     {report.trajectory_plot}")


def _render_stages(seq_dir, results_dir, out_dir, frames, height, png, png_every, no_video, poses, library, top, jobs,
                   body) -> None:  # fmt: skip
    from mvpose.visualise.stage_pictures import render_stages

    if png or no_video or poses != "poses.csv":
        raise click.UsageError("--stages writes only the stage pictures: leave out --png, --no-video and --poses")
    bar = StepProgress()
    try:
        report = render_stages(
            seq_dir,
            results_dir,
            out_dir=out_dir,
            frames=frames,
            png_every=1 if png_every is None else png_every,
            library=library,
            height=height,
            n_hypotheses=top,
            body=body,
            n_threads=jobs,
            progress=lambda done, total: bar("pre-processing and drawing", done, total),
        )
    finally:
        bar.close()
    width, frame_height = report.size
    scale = f"{report.library_scale:g} px/m" + (f" of {report.library.name}" if report.library else " (default)")
    click.echo(
        f"drew the stages of frames {report.frames.start}:{report.frames.stop} (pre-processed from frame "
        f"{report.processed_from}; subject masks at {scale}) at {width}x{frame_height} px"
    )
    click.echo(
        f"  {len(report.png_files)} pictures in {report.png_dir}/: a subject blob in {report.n_subject}, "
        f"hypotheses stored for {report.n_estimated}"
    )
