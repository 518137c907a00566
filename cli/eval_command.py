"""``mvpose eval``: score results folders against ground truth (eq. 7, cm) and write the §4 report."""

from __future__ import annotations

from pathlib import Path

import click
from mvpose_cli.errors import user_errors
from mvpose_cli.progress import StepProgress


class LabelledFolder(click.ParamType):
    """``LABEL=FOLDER`` or ``FOLDER``: a results folder with an optional configuration label."""

    name = "[LABEL=]OUTDIR"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        text = str(value)
        label, sep, folder = text.partition("=")
        # A path that exists as written wins over a label split (a folder may contain '=').
        if not sep or Path(text).exists() or "/" in label or "\\" in label:
            return (None, Path(text))
        if not label.strip() or not folder:
            self.fail(f"{text!r}: write LABEL=OUTDIR with a non-empty label and folder", param, ctx)
        return (label.strip(), Path(folder))


LABELLED_FOLDER = LabelledFolder()


@click.command("eval")
@click.option(
    "--pred",
    "preds",
    multiple=True,
    type=LABELLED_FOLDER,
    help="Results folder of `mvpose estimate` (poses.csv, run.json, hypotheses.h5), optionally LABEL=OUTDIR; "
    "repeat for several configurations of the --gt sequence. OUTDIR may also name one of the folder's .csv pose "
    "tables (e.g. OUTDIR/poses_single_frame.csv).",
)
@click.option(
    "--gt",
    "gt_dir",
    type=click.Path(path_type=Path),
    metavar="SEQDIR|CSV",
    default=None,
    help="Sequence folder with groundtruth.csv that the --pred folders are scored against, or a reference pose "
    "table (.csv) such as the poses.csv of `mvpose triangulate-keypoints` on footage without ground truth.",
)
@click.option(
    "--case",
    "cases",
    multiple=True,
    nargs=2,
    type=(click.Path(path_type=Path), LABELLED_FOLDER),
    metavar="SEQDIR [LABEL=]OUTDIR",
    help="One sequence folder and one results folder; repeat for a batch over many sequences and configurations.",
)
@click.option(
    "--cases",
    "cases_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    metavar="FILE.toml",
    help="TOML file of [[case]] tables: gt = SEQDIR, pred = OUTDIR or {LABEL = OUTDIR, ...} "
    "(paths relative to the file).",
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    metavar="REPORTDIR",
    default=None,
    help="Report folder: report.md, errors.csv, summary.json and PNG plots. Without it, only the table is printed.",
)
@click.option("--no-plots", is_flag=True, help="Write no PNG plots (matplotlib not needed).")
@click.option(
    "--joints",
    type=click.Choice(["all", "arms"]),
    default="all",
    show_default=True,
    help="Keypoints scored: all = eq. 7 over the 8 keypoints; arms = only the six arm joints (shoulders, elbows, "
    "wrists), for ground truth whose torso and head centres are defined otherwise (e.g. from a motion-capture "
    "skeleton). Applies to every table, file and plot, and each names the joints scored.",
)
@click.option(
    "--correct-cm",
    type=click.FloatRange(min=0.0, min_open=True),
    default=10.0,
    show_default=True,
    help="A frame is correct when its pose error is below this (cm); the paper uses 10.",
)
@click.option(
    "--keypoints2d",
    "keypoints_dir",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    metavar="DIR",
    default=None,
    help="Also compare each --pred estimate with these 2D detections (OpenPose JSON, DIR/<camera>_json/): "
    "reprojection distance, PCK and left/right agreement per camera (docs/keypoints2d.md). Needs no ground truth.",
)
@click.option(
    "--seq",
    "seq_dir",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    metavar="SEQDIR",
    default=None,
    help="With --keypoints2d: the sequence folder whose cameras project the estimate  [default: --gt].",
)
@click.option(
    "--min-confidence",
    type=click.FloatRange(0.0, 1.0),
    default=0.5,
    show_default=True,
    help="With --keypoints2d: detected joints below this confidence are ignored.",
)
@click.option(
    "--subject-height",
    "subject_height_m",
    type=click.FloatRange(min=0.0, min_open=True),
    default=1.75,
    show_default=True,
    metavar="M",
    help="With --keypoints2d: the height (m) whose projection at the estimate's torso centre is the "
    "subject's image height (PCK thresholds, distances as a fraction).",
)
@user_errors
def eval_command(
    preds: tuple[tuple[str | None, Path], ...],
    gt_dir: Path | None,
    cases: tuple[tuple[Path, tuple[str | None, Path]], ...],
    cases_file: Path | None,
    out_dir: Path | None,
    no_plots: bool,
    joints: str,
    correct_cm: float,
    keypoints_dir: Path | None,
    seq_dir: Path | None,
    min_confidence: float,
    subject_height_m: float,
) -> None:
    """Score estimates against ground truth with the pose error of eq. 7 (cm), as in §4 of the paper.

    The error of a frame is the mean distance between the estimated and the
    true keypoints (torso and head centres, shoulders, elbows, wrists) of
    person 0. Frames without an estimate are counted as missing, not scored.
    Prints Table 1 (mean ± std, median, share < 10 cm, time per frame); with
    --out also writes report.md (Tables 1 and 2, Fig. 10's numbers, the time
    per stage), errors.csv (per frame), summary.json and the plots of Fig. 13
    (error over time) and Fig. 10 (best of the top K per stage).

    --joints arms scores only the six arm joints (shoulders, elbows, wrists)
    instead of all 8 keypoints, everywhere; the error column names the joints
    scored.

    The "facing right" column, always reported, is N/M: of the M scored
    frames, the N whose left/right labels fit the truth better than with left
    and right exchanged (mean distance of the six arm joints as labelled vs
    swapped; a front/back flip of the body shows as a swap). summary.json and
    errors.csv also give the arm-joint error as labelled and swapped.

    Results folders with the same label are pooled over their sequences;
    different labels for one sequence are compared side by side.

    With --keypoints2d DIR each --pred estimate is also (without --gt: only)
    projected into the cameras of --seq and compared with the 2D detections:
    distance (px, % of the subject's height), PCK and left/right agreement
    per camera; with --out also keypoints2d_<label>.csv/.json/.png.

    \b
    Examples:
      mvpose eval --pred out/est --gt out/sim/smoke
      mvpose eval --gt rigcheck --pred out/rc --joints arms    # arm joints only, and the facing
      mvpose eval --gt out/tri/poses.csv --pred out/real --joints arms    # against triangulated detections
      mvpose eval --gt sim/seq02 --pred full=out/full/seq02 --pred shape-det=out/det/seq02 --out report
      mvpose eval --case sim/seq01 full=out/full/seq01 --case sim/seq02 full=out/full/seq02 --out report
      mvpose eval --cases cases.toml --out report
      mvpose eval --keypoints2d SEQDIR/keypoints2d-blazepose --seq SEQDIR --pred out/real --out report
    """
    from mvpose.evaluate.eval_report import EvalCase, evaluate, load_cases_file

    if seq_dir is not None and keypoints_dir is None:
        raise click.UsageError("--seq goes with --keypoints2d DIR (the sequence whose cameras saw the detections)")
    if keypoints_dir is not None:
        if not preds or (seq_dir or gt_dir) is None:
            raise click.UsageError("--keypoints2d needs --pred [LABEL=]OUTDIR and --seq SEQDIR (or --gt SEQDIR)")
        if seq_dir is None and gt_dir.is_file():
            raise click.UsageError("--gt names a pose table, not a sequence: give --seq SEQDIR for --keypoints2d")
        if gt_dir is None and (cases or cases_file is not None):
            raise click.UsageError("--pred without --gt is compared with --keypoints2d only; give --case/--cases apart")
        from mvpose_cli.keypoints_command import echo_keypoint_reprojection

        echo_keypoint_reprojection(preds, seq_dir or gt_dir, keypoints_dir, out_dir, min_confidence=min_confidence,
                                   subject_height_m=subject_height_m, plots=not no_plots)  # fmt: skip
        if gt_dir is None:
            return
    if preds and gt_dir is None:
        raise click.UsageError("--pred needs --gt SEQDIR, the sequence folder with groundtruth.csv")
    if gt_dir is not None and not preds:
        raise click.UsageError("--gt needs at least one --pred [LABEL=]OUTDIR to score")
    todo = [EvalCase(folder, gt_dir, label) for label, folder in preds]
    todo += [EvalCase(folder, seq, label) for seq, (label, folder) in cases]
    if cases_file is not None:
        todo += load_cases_file(cases_file)
    if not todo:
        raise click.UsageError("nothing to score: give --pred OUTDIR --gt SEQDIR, --case SEQDIR OUTDIR or --cases FILE")
    bar = StepProgress()
    try:
        report = evaluate(
            todo,
            out_dir,
            plots=not no_plots,
            correct_cm=correct_cm,
            joints=joints,
            progress=lambda s, i, n: bar(s, i, n),
        )
    finally:
        bar.close()
    click.echo(report.table_text())
    for r in report.cases:
        e = r.errors
        if r.estimated_on:
            run_json = r.case.pred_dir / "run.json"
            click.echo(f"  note: {run_json} says it was estimated on {r.estimated_on}, not {r.case.seq_dir}")
        if len(e.missing_frames) or len(e.frames_without_groundtruth):
            click.echo(
                f"  {r.case.label} on {r.sequence}: {len(e.missing_frames)} frame(s) without an estimate, "
                f"{len(e.frames_without_groundtruth)} estimated frame(s) without ground truth"
            )
    if out_dir is not None:
        click.echo(f"report written to {out_dir / 'report.md'} ({len(report.files)} files)")
