"""``mvpose fetch-demo``: real footage a user can get from PyPI."""

from __future__ import annotations

from pathlib import Path

import click
from mvpose_cli.errors import user_errors


@click.command("fetch-demo")
@click.argument("name", type=click.Choice(["pose2sim"]))
@click.argument("dest", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--wheel",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Use this pose2sim wheel instead of downloading it.",
)
@click.option("--overwrite", is_flag=True, help="Replace DEST if it exists.")
@user_errors
def fetch_demo_command(name: str, dest: Path, wheel: Path | None, overwrite: bool) -> None:
    """Fetch a demo trial NAME into the sequence folder DEST.

    pose2sim: four calibrated 1088x1920 videos (60 fps, 100 frames) of a person
    balancing in a cluttered lab, from the pose2sim wheel on PyPI (about 50 MB
    download; pip, no install). The Qualisys calibration is converted to
    calibration.toml.

    \b
    Example:
      mvpose fetch-demo pose2sim data/balancing && mvpose check-sequence data/balancing
    """
    from mvpose.sequence.fetch_demo import fetch_pose2sim_demo

    if wheel is None:
        click.echo("downloading the pose2sim wheel from PyPI (about 50 MB) ...", err=True)
    path = fetch_pose2sim_demo(dest, wheel=wheel, overwrite=overwrite)
    n = len(list((path / "videos").glob("*.mp4")))
    click.echo(f"wrote {path}: {n} videos, calibration.toml (converted from calibration.qca.txt), sequence.toml")
