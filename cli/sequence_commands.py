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
@click.option(
    "--library",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Also check this library file (format, body model, content hash, tree structure) as `estimate` would.",
)
@user_errors
def check_sequence(seq: Path, frame_rate: float | None, decode: bool, library: Path | None) -> None:
    """Check the sequence folder SEQ and summarise it.

    SEQ holds calibration.toml, videos/<camera>.mp4 or images/<camera>/*.png,
    and optionally background/<camera>.png, groundtruth.csv and sequence.toml.
    Everything `estimate` would refuse is refused here (the calibration against
    the decoded frames and the scene's floor, every plate, the ground truth and,
    with --library, the library), with the file and the fix; what is only odd
    (a few pixels of cropping, a camera very high) is a warning.

    Example: mvpose fetch-demo pose2sim data/balancing && mvpose check-sequence data/balancing --decode
    """
    from mvpose.sequence.sequence_folder import check_sequence_files, open_sequence

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sequence = open_sequence(seq, frame_rate=frame_rate)
        try:
            files = check_sequence_files(sequence)
        except BaseException:
            sequence.close()
            raise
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
        rows = f" ({files['groundtruth_rows']} rows, {files['groundtruth_frames']} frames)" if gt else ""
        click.echo(f"  ground truth: {gt.name if gt else 'none'}{rows}")
        if library is not None:
            from mvpose.library.build import open_library

            lib = open_library(library, verify=True)
            grid, tree = lib.pose_grid(), lib.exemplar_tree()
            click.echo(
                f"  library {library}: intact (content hash checked), {grid.n_poses} poses, {tree.n_nodes} tree nodes"
            )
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
