"""``mvpose check-objective``: is a wrong estimate a search failure or an objective failure?"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import click
from mvpose_cli.errors import user_errors
from mvpose_cli.estimate_command import FrameRange
from mvpose_cli.progress import StepProgress


@click.command("check-objective")
@click.option(
    "--seq",
    "seq_dir",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Sequence folder the poses were estimated on.",
)
@click.option(
    "--results",
    "results_dir",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Results folder of `mvpose estimate` (poses.csv, run.json).",
)
@click.option(
    "--reference",
    "reference_path",
    required=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    metavar="CSV",
    help="Reference poses: a groundtruth.csv, or the poses.csv of `mvpose triangulate-keypoints`.",
)
@click.option("--frames", type=FrameRange(), default=None, help="Frame range A:B (0-based, end exclusive).")
@click.option("--every", type=click.IntRange(min=1), default=10, show_default=True, help="Check every N-th frame.")
@click.option(
    "--library",
    "library_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="The estimate's library (default: the one run.json names).",
)
@click.option(
    "--out",
    "out_csv",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the table as CSV.",
)
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=2, show_default=True, help="Threads.")
@user_errors
def check_objective_command(
    seq_dir: Path,
    results_dir: Path,
    reference_path: Path,
    frames: tuple[int, int | None] | None,
    every: int,
    library_path: Path | None,
    out_csv: Path | None,
    jobs: int,
) -> None:
    """Tell a search failure from an objective failure, frame by frame.

    For every N-th frame the reference is fitted by the body model (inverse
    kinematics), refined by the local optimisation, and scored by eq. 9 beside
    the estimate, with the run's own settings (read from run.json). A frame's
    verdict is "search" when eq. 9 prefers the reference fit (the cascade did
    not propose it; a wider search may help, unless eq. 9 prefers yet another
    wrong pose to both) and "objective" when it prefers the estimate (the
    features, the body or the likelihood must change). Distances are the arm joints' mean (shoulders,
    elbows, wrists) to the reference, in cm.

    \b
    Examples:
      mvpose check-objective --seq rigcheck --results out/rc --reference rigcheck/groundtruth.csv
      mvpose triangulate-keypoints --seq trial --keypoints2d trial/keypoints2d-blazepose --out out/tri
      mvpose check-objective --seq trial --results out/real --reference out/tri/poses.csv --every 5
    """
    from mvpose.body.body_model import load_body_model
    from mvpose.errors import MvposeError
    from mvpose.estimate.estimate_config import estimate_config_from_dict
    from mvpose.estimate.single_frame import SingleFramePipeline
    from mvpose.evaluate.objective_check import check_objective
    from mvpose.export.results_folder import results_body
    from mvpose.sequence.pose_table import read_pose_table
    from mvpose.sequence.sequence_folder import open_sequence

    run_json = results_dir / "run.json"
    if not run_json.is_file():
        raise MvposeError(f"{results_dir} holds no run.json: give the results folder of `mvpose estimate`")
    run = json.loads(run_json.read_text(encoding="utf-8"))
    config = estimate_config_from_dict(run.get("config", {}), f"{run_json}: config")
    library = library_path or Path(run.get("library", ""))
    if not library.is_file():
        raise MvposeError(f"the library {library} that {run_json} names does not exist: give it with --library")
    sequence = open_sequence(seq_dir)
    start, stop = (0, sequence.n_frames) if frames is None else (frames[0], frames[1] or sequence.n_frames)
    wanted = range(start, min(stop, sequence.n_frames), every)
    estimate = read_pose_table(results_dir / "poses.csv")
    reference = read_pose_table(reference_path)
    pipeline = SingleFramePipeline(library, sequence, config, n_jobs=jobs)
    body = results_body(results_dir)
    if body is not None:  # the body the run estimated with (given, or adapted to the subject)
        pipeline.use_body(load_body_model(body))
    bar = StepProgress()
    try:
        rows = check_objective(
            pipeline, sequence, estimate, reference, wanted, progress=lambda i, n: bar("pre-processing", i, n)
        )
    finally:
        bar.close()
    if not rows:
        raise MvposeError(
            "no frame could be checked: none has an estimate, a subject and all arm joints in the reference"
        )
    header = ("frame", "estimate_cm", "fit_cm", "refined_cm", "estimate_score", "fit_score", "refined_score", "verdict")
    click.echo(
        f"{'frame':>6} {'estimate cm':>12} {'fit cm':>7} {'refined cm':>11} "
        f"{'estimate eq.9':>14} {'fit eq.9':>9} {'refined eq.9':>13}  verdict"
    )
    for r in rows:
        click.echo(
            f"{r.frame:>6} {r.estimate_cm:>12.1f} {r.fit_cm:>7.1f} {r.refined_cm:>11.1f} "
            f"{r.estimate_score:>14.3f} {r.fit_score:>9.3f} {r.refined_score:>13.3f}  {r.verdict}"
        )
    n_search = sum(r.verdict == "search" for r in rows)
    click.echo(
        f"{len(rows)} frames: search {n_search}, objective {len(rows) - n_search} "
        "(objective: eq. 9 prefers the estimate to the reference fit)"
    )
    if out_csv is not None:
        out_csv.parent.mkdir(parents=True, exist_ok=True)
        with out_csv.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(header)
            for r in rows:
                w.writerow(
                    [
                        r.frame,
                        r.estimate_cm,
                        r.fit_cm,
                        r.refined_cm,
                        r.estimate_score,
                        r.fit_score,
                        r.refined_score,
                        r.verdict,
                    ]
                )
        click.echo(f"table written to {out_csv}")
