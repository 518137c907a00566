"""``mvpose check-sequence``: validate a sequence folder before a long run."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import click
from mvpose_cli.errors import user_errors


@click.command("check-sequence")
@click.argument("seq", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--frame-rate",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    help="Frames per second, for image folders without a sequence.toml.",
)
@click.option(
    "--decode/--no-decode",
    default=False,
    show_default=True,
    help="Decode every frame of every camera (finds truncated or corrupt videos).",
)
@user_errors
def check_sequence(seq: Path, frame_rate: float | None, decode: bool) -> None:
    """Check the sequence folder SEQ and summarise it.

    SEQ holds calibration.toml, videos/<camera>.mp4 or images/<camera>/*.png,
    and optionally background/<camera>.png, groundtruth.csv and sequence.toml.
    Problems are reported with the file and the fix; size mismatches between
    video and calibration are reported as warnings when they are harmless.

    Example: mvpose fetch-demo pose2sim data/balancing && mvpose check-sequence data/balancing --decode
    """
    from mvpose.sequence.sequence_folder import open_sequence

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sequence = open_sequence(seq, frame_rate=frame_rate)
    for w in caught:
        click.echo(f"warning: {w.message}", err=True)
    with sequence:
        click.echo(
            f"sequence {seq}: {sequence.n_cameras} cameras, {sequence.n_frames} frames at "
            f"{sequence.frame_rate:g} fps ({sequence.n_frames / sequence.frame_rate:.2f} s)"
        )
        for cam, media in zip(sequence.cameras, sequence.media_names, strict=True):
            plate = "plate" if sequence.background_plates.path(cam.name) else "no plate"
            c = cam.centre
            click.echo(
                f"  {cam.name:<12} media {media:<12} {cam.width}x{cam.height}  "
                f"centre ({c[0]:+.2f}, {c[1]:+.2f}, {c[2]:+.2f}) m  {plate}"
            )
        gt = sequence.groundtruth_path
        click.echo(f"  ground truth: {gt.name if gt else 'none'}")
        if decode:
            with click.progressbar(
                sequence.iter_frames(),
                length=len(sequence.frames),
                label="decoding",
                show_pos=True,
                file=sys.stderr,
            ) as bar:
                for _ in bar:
                    pass
            click.echo(f"  decoded all {len(sequence.frames)} frames of every camera")
