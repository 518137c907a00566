"""``mvpose eval``: score results folders against ground truth and write the §4 report.

A *case* is one results folder (``mvpose estimate --out``) scored against one
sequence folder's ``groundtruth.csv`` under a configuration label.  Several
results folders for the same sequence with different labels are the rows of
Table 1 and the curves of Fig. 13; the same label over several sequences is
pooled into one row ("over the data set", like the paper's tables).

The report folder holds:

* ``report.md``: Table 1's form (mean ± std of the per-frame eq. 7 error, cm,
  median, fraction < 10 cm, frames missing, time per frame from run.json, the
  frames facing the right way) and Table 2's form (per keypoint) per
  configuration, overall and per sequence;
  Fig. 10's numbers; the time per frame by stage; links to the plots; the
  command line that reproduces it;
* ``errors.csv``: one row per configuration, sequence and frame;
* ``summary.json``: every number of the report;
* the plots (:mod:`mvpose.evaluate.eval_plots`): ``pose_error_over_time_<sequence>.png``
  per sequence and ``best_of_top_k_<configuration>.png`` per configuration
  whose results folders have ``hypotheses.h5`` with verification stages.

``joints="arms"`` scores only the six arm joints (shoulders, elbows, wrists)
instead of eq. 7's 8 keypoints, in every table, file and plot, for ground
truth whose torso and head centres are defined otherwise; each output names
the joints it scored.  The facing (frames whose left/right labels fit the
truth better than exchanged, :mod:`mvpose.evaluate.pose_errors`) is reported
either way.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shlex
import tomllib
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpose.errors import MvposeError
from mvpose.evaluate.pose_errors import (
    CORRECT_CM,
    JOINT_SET_TEXT,
    KEYPOINT_LABELS,
    ErrorSummary,
    FrameErrors,
    best_of_top_k,
    format_frames,
    frame_errors,
    hypothesis_errors_cm,
    joint_indices,
    pool_best_of_top_k,
    summarise_errors,
)
from mvpose.sequence.pose_table import KEYPOINT_NAMES, PoseTable, read_pose_table

#: Label of a results folder when none is given and each sequence has one results folder.
DEFAULT_LABEL = "estimate"
#: K values of Fig. 10 (the plot) and those shown in the report's table (the paper quotes 10 and 50).
TOP_K = tuple(range(1, 101))
TOP_K_TABLE = (1, 10, 50, 100)


@dataclass(frozen=True)
class EvalCase:
    """One results folder ``pred_dir`` scored against the sequence folder ``seq_dir`` as configuration ``label``.

    ``pred_dir`` is the folder (its ``poses.csv`` is scored) or one of its
    ``.csv`` pose tables (e.g. ``poses_single_frame.csv``); run.json and
    hypotheses.h5 are read from beside the table.

    ``label`` None: :data:`DEFAULT_LABEL`, or the results folder's name where
    the sequence has several results folders (see :func:`evaluate`).
    """

    pred_dir: Path
    seq_dir: Path
    label: str | None = None


@dataclass(frozen=True)
class RunTimes:
    """Time per frame from a results folder's run.json: total and by stage (s), over ``frames`` computed frames."""

    seconds_per_frame: float
    stage_seconds: dict[str, float]
    frames: int
    sequence: str | None = None


@dataclass
class CaseResult:
    """The scores of one :class:`EvalCase`; ``sequence`` is the sequence's name in the report."""

    case: EvalCase
    sequence: str
    errors: FrameErrors
    summary: ErrorSummary
    times: RunTimes | None
    top_k: dict[str, dict[int, float]] = field(default_factory=dict)
    top_k_frames: dict[str, int] = field(default_factory=dict)
    hypothesis_errors: dict[int, np.ndarray] = field(default_factory=dict)

    @property
    def estimated_on(self) -> str | None:
        """The sequence run.json names when it is not ``case.seq_dir`` (results scored against another sequence?)."""
        named = self.times.sequence if self.times else None
        if named and not self.case.seq_dir.is_file() and Path(named).resolve() != self.case.seq_dir.resolve():
            return named
        return None


@dataclass
class EvalReport:
    """What :func:`evaluate` computed and wrote.

    ``overall[label]`` pools the cases of a configuration over its sequences;
    ``times[label]`` is its run.json time per frame weighted by frames (None
    without run.json); ``top_k[label]`` Fig. 10's pooled curves.  ``files``
    lists what was written (empty when ``out_dir`` is None).  ``joints``:
    the joint set scored ("all": eq. 7; "arms": the six arm joints).
    """

    out_dir: Path | None
    cases: list[CaseResult]
    labels: list[str]
    overall: dict[str, ErrorSummary]
    times: dict[str, RunTimes | None]
    top_k: dict[str, tuple[dict[str, dict[int, float]], dict[str, int]]]
    command_line: str
    correct_cm: float
    joints: str = "all"
    files: list[Path] = field(default_factory=list)

    def table_text(self) -> str:
        """Table 1 as aligned plain text: one row per case, then per configuration over all its sequences.

        The error column names the joints scored ("all 8" or "arms"); "facing right" is N/M scored frames.
        """
        scored = "all 8" if self.joints == "all" else self.joints
        head = ("configuration", "sequence", "frames", "scored", "missing", f"mean±std cm ({scored})", "median",
                f"<{self.correct_cm:g}cm", "s/frame", "facing right")  # fmt: skip
        rows = [_text_row(r.case.label, r.sequence, r.summary, r.times) for r in self.cases]
        if len(self.cases) > len(self.labels):
            rows += [_text_row(k, "all", self.overall[k], self.times[k]) for k in self.labels]
        widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=True)]
        lines = ["  ".join(str(x).ljust(w) for x, w in zip(row, widths, strict=True)).rstrip() for row in (head, *rows)]
        return "\n".join(lines)


def _fmt(x: float | None, digits: int = 2) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _pct(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{100 * x:.1f} %"


def _text_row(label: str, sequence: str, s: ErrorSummary, t: RunTimes | None) -> tuple[str, ...]:
    mean = f"{_fmt(s.mean_cm)} ± {_fmt(s.std_cm)}"
    return (label, sequence, str(s.n_frames), str(s.n_scored), str(s.n_missing), mean, _fmt(s.median_cm),
            _pct(s.fraction_below), _fmt(t.seconds_per_frame if t else None, 3), s.facing_text)  # fmt: skip


def _safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "unnamed"


def _md(text: str) -> str:
    return str(text).replace("|", "\\|")


def load_cases_file(path: str | Path) -> list[EvalCase]:
    """Cases from a TOML file: ``[[case]]`` tables with ``gt`` (sequence folder) and ``pred``.

    ``pred`` is a results folder (unlabelled: see :class:`EvalCase`) or a table
    of label -> results folder.  Relative paths are relative to the file.  Example::

        [[case]]
        gt = "sim/seq01"
        pred = { full = "out/full/seq01", shape-det = "out/det/seq01" }
    """
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise MvposeError(f"cases file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise MvposeError(f"{path}: not valid TOML ({exc})") from None
    unknown = sorted(set(data) - {"case"})
    tables = data.get("case")
    if unknown or not isinstance(tables, list) or not tables:
        raise MvposeError(
            f"{path}: expected [[case]] tables with keys gt and pred"
            + (f"; unknown top-level key(s) {', '.join(unknown)}" if unknown else "")
        )
    base = path.parent
    cases = []
    for i, t in enumerate(tables, 1):
        bad = sorted(set(t) - {"gt", "pred"}) if isinstance(t, dict) else []
        if not isinstance(t, dict) or bad or "gt" not in t or "pred" not in t:
            raise MvposeError(
                f"{path}, case {i}: needs keys gt (sequence folder) and pred (results folder, or a table "
                f"label = folder)" + (f"; unknown key(s) {', '.join(bad)}" if bad else "")
            )
        gt, pred = t["gt"], t["pred"]
        preds = {None: pred} if isinstance(pred, str) else pred
        paths_ok = isinstance(preds, dict) and all(isinstance(v, str) for v in preds.values())
        if not isinstance(gt, str) or not paths_ok:
            raise MvposeError(f"{path}, case {i}: gt must be a path, pred a path or a table of label = path")
        for label, folder in preds.items():
            cases.append(EvalCase(base / folder, base / gt, label))
    return cases


def _results_folder(pred: Path) -> Path:
    """The poses table of a results folder: ``pred/poses.csv``, or ``pred`` itself when it is a .csv file."""
    if pred.is_file() and pred.suffix.lower() == ".csv":
        return pred  # another table of the folder, e.g. poses_single_frame.csv or poses_online.csv
    if not pred.is_dir():
        raise MvposeError(f"results folder {pred} does not exist (write one with `mvpose estimate --out`)")
    poses = pred / "poses.csv"
    if not poses.is_file():
        raise MvposeError(
            f"{pred} holds no poses.csv, so it is not a results folder of `mvpose estimate`; "
            "point at the folder given to `mvpose estimate --out` (or at one of its .csv pose tables)"
        )
    return poses


def _groundtruth_file(seq_dir: Path) -> Path:
    # A reference pose table may stand in for a sequence folder, e.g. the poses.csv of `mvpose
    # triangulate-keypoints` on footage without ground truth.
    if seq_dir.is_file():
        if seq_dir.suffix.lower() != ".csv":
            raise MvposeError(f"{seq_dir} is neither a sequence folder nor a .csv pose table to score against")
        return seq_dir
    if not seq_dir.is_dir():
        raise MvposeError(f"sequence folder {seq_dir} does not exist")
    gt = seq_dir / "groundtruth.csv"
    if not gt.is_file():
        raise MvposeError(
            f"{seq_dir} holds no groundtruth.csv, so its estimates cannot be scored; "
            "give the sequence folder with ground truth (`mvpose simulate` writes one)"
        )
    return gt


def read_run_times(pred_dir: str | Path) -> RunTimes | None:
    """Time per frame (total and by stage, s) from ``run.json`` in ``pred_dir``; None when there is none.

    The total is the wall time per frame where the run recorded it (``wall_seconds_per_frame``: with
    pre-processing run one frame ahead the stage times overlap), else the sum of the stages."""
    path = Path(pred_dir) / "run.json"
    if not path.is_file():
        return None
    try:
        run = json.loads(path.read_text(encoding="utf-8"))
        stages = {str(k): float(v) for k, v in dict(run.get("seconds_per_frame_mean_by_stage", {})).items()}
        total = float(run.get("wall_seconds_per_frame") or run.get("seconds_per_frame", sum(stages.values())))
        frames = dict(run.get("frames", {}))
        n = int(frames.get("computed", frames.get("count", 0)) or 0)
    except (ValueError, TypeError, AttributeError) as exc:
        raise MvposeError(f"{path}: not a run.json written by `mvpose estimate` ({exc})") from None
    sequence = run.get("sequence")
    return RunTimes(total, stages, n, str(sequence) if sequence else None)


def _pool_times(times: list[RunTimes | None]) -> RunTimes | None:
    given = [t for t in times if t is not None]
    if not given:
        return None
    w = np.array([max(t.frames, 0) for t in given], dtype=np.float64)
    w = w if w.sum() > 0 else np.ones(len(given))
    stages = list(dict.fromkeys(s for t in given for s in t.stage_seconds))
    return RunTimes(
        float(np.average([t.seconds_per_frame for t in given], weights=w)),
        {s: float(np.average([t.stage_seconds.get(s, 0.0) for t in given], weights=w)) for s in stages},
        int(sum(t.frames for t in given)),
    )


def _folder_label(pred: Path) -> str:
    """Default label of a results folder (its name) or of one of its tables (the table's stem)."""
    pred = pred.resolve()
    return pred.stem if pred.is_file() else pred.name


def _resolve_cases(pairs: Sequence, labels: Sequence[str] | None) -> list[EvalCase]:
    cases = []
    for item in pairs:
        if isinstance(item, EvalCase):
            cases.append(item)
        elif len(item) in (2, 3):
            cases.append(EvalCase(Path(item[0]), Path(item[1]), *(item[2:] or (None,))))
        else:
            raise MvposeError(f"evaluate: each pair is (pred_dir, seq_dir) or (pred_dir, seq_dir, label); got {item!r}")
    if not cases:
        raise MvposeError("nothing to evaluate: give at least one results folder and its sequence folder")
    if labels is not None:
        if len(labels) != len(cases):
            raise MvposeError(f"{len(labels)} labels for {len(cases)} results folders; give one label per folder")
        cases = [EvalCase(c.pred_dir, c.seq_dir, str(lab)) for c, lab in zip(cases, labels, strict=True)]
    per_sequence = Counter(c.seq_dir.resolve() for c in cases)
    # An unlabelled results folder is "estimate", unless its sequence has several: then its folder name.
    cases = [
        c
        if c.label is not None
        else EvalCase(
            c.pred_dir, c.seq_dir, _folder_label(c.pred_dir) if per_sequence[c.seq_dir.resolve()] > 1 else DEFAULT_LABEL
        )
        for c in cases
    ]
    seen: dict[tuple[str, Path], Path] = {}
    for c in cases:
        if not c.label.strip() or any(ch in c.label for ch in "=/\\\n"):
            raise MvposeError(
                f"configuration label {c.label!r} for {c.pred_dir}: use a non-empty name without '=', '/' or '\\'"
            )
        key = (c.label, c.seq_dir.resolve())
        if key in seen:
            raise MvposeError(
                f"configuration {c.label!r} is given twice for sequence {c.seq_dir} ({seen[key]} and {c.pred_dir}); "
                "give each results folder its own label (LABEL=FOLDER)"
            )
        seen[key] = c.pred_dir
    return cases


def _sequence_names(cases: list[EvalCase]) -> dict[Path, str]:
    names: dict[Path, str] = {}
    taken: set[str] = set()
    for c in cases:
        key = c.seq_dir.resolve()
        if key in names:
            continue
        base = (key.parent.name if key.is_file() else key.name) or "sequence"
        name, i = base, 2
        while name in taken:
            name, i = f"{base}-{i}", i + 1
        names[key] = name
        taken.add(name)
    return names


def canonical_command_line(
    cases: Sequence[EvalCase], out_dir: Path | None, plots: bool, correct_cm: float, joints: str = "all"
) -> str:
    """The ``mvpose eval`` command that reproduces an evaluation of ``cases`` (absolute paths)."""
    words = ["mvpose", "eval"]
    for c in cases:
        words += ["--case", str(c.seq_dir.resolve()), f"{c.label}={c.pred_dir.resolve()}"]
    if out_dir is not None:
        words += ["--out", str(Path(out_dir).resolve())]
    if not plots:
        words.append("--no-plots")
    if correct_cm != CORRECT_CM:
        words += ["--correct-cm", f"{correct_cm:g}"]
    if joints != "all":
        words += ["--joints", joints]
    return shlex.join(words)


def _score_case(case: EvalCase, name: str, correct_cm: float, with_hypotheses: bool, joints: str) -> CaseResult:
    poses = _results_folder(case.pred_dir)
    folder = poses.parent  # run.json and hypotheses.h5 sit beside the table
    gt_path = _groundtruth_file(case.seq_dir)
    estimate: PoseTable = read_pose_table(poses)
    groundtruth = read_pose_table(gt_path)
    errors = frame_errors(estimate, groundtruth, estimate_name=str(poses), groundtruth_name=str(gt_path), joints=joints)
    result = CaseResult(case, name, errors, summarise_errors(errors, correct_cm), read_run_times(folder))
    hyp = folder / "hypotheses.h5"
    if with_hypotheses and hyp.is_file():
        result.top_k, result.top_k_frames = best_of_top_k(hyp, gt_path, TOP_K, joints=joints)
        result.hypothesis_errors = hypothesis_errors_cm(hyp, groundtruth, joints=joints)
    return result


def evaluate(
    pairs: Sequence,
    out_dir: str | Path | None,
    labels: Sequence[str] | None = None,
    command_line: str | None = None,
    *,
    plots: bool = True,
    correct_cm: float = CORRECT_CM,
    joints: str = "all",
    progress: Callable[[str, int, int], None] | None = None,
) -> EvalReport:
    """Score each (results folder, sequence folder) pair against its ground truth (eq. 7, §4) and write the report.

    ``pairs``: (pred_dir, seq_dir) or (pred_dir, seq_dir, label) tuples or
    :class:`EvalCase` objects; ``labels``: one configuration label per pair,
    overriding theirs (an unlabelled pair is ``"estimate"``, or the results
    folder's name where its sequence has several).  ``out_dir``:
    the report folder (created; ``report.md``, ``errors.csv``, ``summary.json``
    and the PNG plots are overwritten), or None to compute Table 1's and
    Table 2's numbers only (hypotheses.h5, for Figs. 10 and 13, is then not read).
    ``command_line`` is recorded in the report (default: the equivalent
    ``mvpose eval --case ...``).  ``plots=False`` skips the PNGs (no
    matplotlib needed).  ``joints``: "all" scores eq. 7 over the 8 keypoints,
    "arms" only the six arm joints (shoulders, elbows, wrists), everywhere;
    the facing is reported either way.  ``progress(step, done, total)`` is
    called per case.
    """
    joint_indices(joints)  # an unknown joint set fails before any work
    if not (correct_cm > 0 and math.isfinite(correct_cm)):
        raise MvposeError(f"correct_cm must be a positive number of centimetres, got {correct_cm}")
    cases = _resolve_cases(pairs, labels)
    for c in cases:  # every folder checked before any is scored: a typo fails at once
        _results_folder(c.pred_dir)
        _groundtruth_file(c.seq_dir)
    if out_dir is not None and plots:
        from mvpose.evaluate.eval_plots import require_matplotlib

        require_matplotlib()  # fail before the work when matplotlib is missing
    names = _sequence_names(cases)
    results = []
    for i, c in enumerate(cases):
        results.append(
            _score_case(c, names[c.seq_dir.resolve()], correct_cm, with_hypotheses=out_dir is not None, joints=joints)
        )
        if progress is not None:
            progress("scoring", i + 1, len(cases))
    label_order = list(dict.fromkeys(c.label for c in cases))
    mine = {k: [r for r in results if r.case.label == k] for k in label_order}
    report = EvalReport(
        out_dir=Path(out_dir) if out_dir is not None else None,
        cases=results,
        labels=label_order,
        overall={k: summarise_errors([r.errors for r in rs], correct_cm) for k, rs in mine.items()},
        times={k: _pool_times([r.times for r in rs]) for k, rs in mine.items()},
        top_k={k: pool_best_of_top_k((r.top_k, r.top_k_frames) for r in rs if r.top_k) for k, rs in mine.items()},
        command_line=command_line or canonical_command_line(cases, out_dir, plots, correct_cm, joints),
        correct_cm=correct_cm,
        joints=joints,
    )
    if out_dir is not None:
        _write_report(report, plots, progress)
    return report


def _write_plots(report: EvalReport, progress) -> dict[str, list[Path]]:
    from mvpose.evaluate.eval_plots import plot_best_of_top_k, plot_pose_error_over_time

    out = report.out_dir
    written: dict[str, list[Path]] = {}
    sequences = list(dict.fromkeys(r.sequence for r in report.cases))
    total = len(sequences) + sum(1 for k in report.labels if report.top_k[k][0])
    done = 0
    for seq in sequences:
        rs = [r for r in report.cases if r.sequence == seq]
        curves = {r.case.label: (r.errors.frame, r.errors.error_cm) for r in rs}
        background = next((r for r in rs if r.hypothesis_errors), None)
        path = out / f"pose_error_over_time_{_safe_name(seq)}.png"
        plot_pose_error_over_time(
            path,
            curves,
            background.hypothesis_errors if background else None,
            title=f"{seq}: pose error over time (Fig. 13's form), {JOINT_SET_TEXT[report.joints]}",
            background_label=background.case.label if background and len(rs) > 1 else "",
            correct_cm=report.correct_cm,
            ylabel=_error_axis_label(report.joints),
        )
        written.setdefault(seq, []).append(path)
        done += 1
        if progress is not None:
            progress("plotting", done, total)
    for k in report.labels:
        curves, n_frames = report.top_k[k]
        if not curves:
            continue
        path = out / f"best_of_top_k_{_safe_name(k)}.png"
        n_seq = len({r.sequence for r in report.cases if r.case.label == k and r.top_k})
        title = f"{k}: best of the top K (Fig. 10's form), {n_seq} sequence(s), {JOINT_SET_TEXT[report.joints]}"
        ylabel = f"best {_error_axis_label(report.joints).replace('pose error', 'pose error among top K')}"
        plot_best_of_top_k(path, curves, n_frames=n_frames, title=title, ylabel=ylabel)
        written.setdefault(f"label:{k}", []).append(path)
        done += 1
        if progress is not None:
            progress("plotting", done, total)
    return written


def _error_axis_label(joints: str) -> str:
    return "pose error, eq. 7 (cm)" if joints == "all" else f"pose error, {joints} joints only (cm)"


def _table1(
    rows: list[tuple[str, ErrorSummary, RunTimes | None]], correct_cm: float, first: str, joints: str = "all"
) -> list[str]:
    scored = "8 keypoints" if joints == "all" else f"{len(joint_indices(joints))} {joints.rstrip('s')} joints"
    lines = [
        f"| {first} | Frames | Scored | Missing | Mean pose error, {scored} (cm) | Std. dev. (cm) | Median (cm) "
        f"| < {correct_cm:g} cm | Time per frame (s) | Facing right |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, s, t in rows:
        lines.append(
            f"| {_md(name)} | {s.n_frames} | {s.n_scored} | {s.n_missing} | {_fmt(s.mean_cm)} | {_fmt(s.std_cm)} "
            f"| {_fmt(s.median_cm)} | {_pct(s.fraction_below)} | {_fmt(t.seconds_per_frame if t else None, 3)} "
            f"| {s.facing_text} ({_pct(s.facing_right_fraction)}) |"
        )
    return lines


def _table2(rows: list[tuple[str, ErrorSummary]], joints: str = "all") -> list[str]:
    labels = [KEYPOINT_LABELS[i] for i in joint_indices(joints)]
    lines = [
        "| Configuration | | " + " | ".join(labels) + " |",
        "| --- | --- |" + " ---: |" * len(labels),
    ]
    for name, s in rows:
        lines.append(f"| {_md(name)} | Avg. pose error | " + " | ".join(_fmt(v) for v in s.keypoint_mean_cm) + " |")
        lines.append(f"| {_md(name)} | Std. dev. | " + " | ".join(_fmt(v) for v in s.keypoint_std_cm) + " |")
    return lines


def _stage_table(rows: list[tuple[str, RunTimes | None]]) -> list[str]:
    stages = list(dict.fromkeys(s for _, t in rows if t for s in t.stage_seconds))
    if not stages:
        return ["No run.json with per-stage times in these results folders."]
    lines = [
        "| Configuration | " + " | ".join(s.replace("_", " ") for s in stages) + " | total |",
        "| --- |" + " ---: |" * (len(stages) + 1),
    ]
    for name, t in rows:
        cells = [_fmt(t.stage_seconds.get(s) if t else None, 3) for s in stages]
        lines.append(f"| {_md(name)} | " + " | ".join(cells) + f" | {_fmt(t.seconds_per_frame if t else None, 3)} |")
    return lines


def _top_k_table(report: EvalReport) -> list[str]:
    rows = [(k, *report.top_k[k]) for k in report.labels if report.top_k[k][0]]
    if not rows:
        return ["No hypotheses.h5 with verification stages in these results folders."]
    lines = [
        "| Configuration | Stage | Frames | " + " | ".join(f"K = {k}" for k in TOP_K_TABLE) + " |",
        "| --- | --- | ---: |" + " ---: |" * len(TOP_K_TABLE),
    ]
    for label, curves, n_frames in rows:
        for stage, per_k in curves.items():
            cells = [_fmt(per_k.get(k)) for k in TOP_K_TABLE]
            name = stage.replace("_", " ")
            lines.append(f"| {_md(label)} | {name} | {n_frames[stage]} | " + " | ".join(cells) + " |")
    return lines


def _facing_table(report: EvalReport) -> list[str]:
    lines = [
        "Arm joints as labelled and with left and right exchanged (mean over scored frames, cm):",
        "",
        "| Configuration | Sequence | Arm joints (cm) | Left/right exchanged (cm) | Facing right |",
        "| --- | --- | ---: | ---: | ---: |",
    ]
    rows = [(r.case.label, r.sequence, r.summary) for r in report.cases]
    if len(report.cases) > len(report.labels):
        rows += [(k, "all", report.overall[k]) for k in report.labels]
    for name, seq, s in rows:
        lines.append(
            f"| {_md(name)} | {_md(seq)} | {_fmt(s.arm_mean_cm)} | {_fmt(s.arm_swapped_mean_cm)} "
            f"| {s.facing_text} ({_pct(s.facing_right_fraction)}) |"
        )
    return lines


def _report_markdown(report: EvalReport, plots: dict[str, list[Path]]) -> str:
    c = report.correct_cm
    j = report.joints
    n_seq = len({r.sequence for r in report.cases})
    if j == "all":
        measure = (
            "The pose error of a frame is eq. 7: the mean Euclidean distance (cm) between the estimated and the "
            "ground-truth keypoints B (torso centre, head centre, shoulders, elbows, wrists) of the subject "
            "(person 0)."
        )
    else:
        measure = (
            f"Joints scored: {JOINT_SET_TEXT[j]} (`--joints {j}`). The pose error of a frame is the mean Euclidean "
            "distance (cm) between the estimated and the ground-truth joints of that set of the subject (person 0); "
            "the other keypoints of eq. 7 are not scored."
        )
    title = "(§4, eq. 7)" if j == "all" else f", {j.rstrip('s')} joints only"
    lines = [
        f"# Pose error against ground truth {title}".replace(" ,", ","),
        "",
        "Reproduce with:",
        "",
        "```",
        report.command_line,
        "```",
        "",
        f"{measure} Mean, standard deviation (population) and median are over the frames with an estimate, "
        f"pooled over sequences; a frame is correct below {c:g} cm. *Frames*: frames with ground truth in the "
        "estimate's frame range; *Missing*: those without an estimate (left out of the mean, counted here). "
        "Time per frame: from each results folder's run.json, weighted by frames. *Facing right*: scored frames "
        "whose left/right labels fit the truth better than with left and right exchanged (mean distance of the "
        "six arm joints; a front/back flip of the body shows as a swap).",
        "",
        f"## Table 1: mean pose error per configuration ({n_seq} sequence(s))",
        "",
        *_table1([(k, report.overall[k], report.times[k]) for k in report.labels], c, "Configuration", j),
        "",
        *_facing_table(report),
        "",
        f"## Table 2: pose error per keypoint ({'summands of eq. 7' if j == 'all' else j + ' only'}, cm; "
        f"{n_seq} sequence(s))",
        "",
        *_table2([(k, report.overall[k]) for k in report.labels], j),
        "",
        "## Fig. 10: best of the top K hypotheses after each verification stage "
        f"({'cm' if j == 'all' else j + ' only, cm'})",
        "",
        *_top_k_table(report),
        "",
    ]
    for k in report.labels:
        for p in plots.get(f"label:{k}", []):
            lines += [f"![{_md(k)}: best of the top K]({p.name})", ""]
    lines += [
        "## Time per frame by stage (s, run.json)",
        "",
        *_stage_table([(k, report.times[k]) for k in report.labels]),
        "",
        "## Sequences",
        "",
    ]
    for seq in dict.fromkeys(r.sequence for r in report.cases):
        rs = [r for r in report.cases if r.sequence == seq]
        lines += [f"### {_md(seq)}", "", f"Sequence folder: `{rs[0].case.seq_dir.resolve()}`", ""]
        lines += _table1([(r.case.label, r.summary, r.times) for r in rs], c, "Configuration", j)
        lines += ["", *_table2([(r.case.label, r.summary) for r in rs], j), ""]
        for r in rs:
            e = r.errors
            lines.append(
                f"- **{_md(r.case.label)}** (`{r.case.pred_dir.resolve()}`): frames evaluated "
                f"{format_frames(e.frame)}; without an estimate: {format_frames(e.missing_frames)}; "
                f"in poses.csv without ground truth: {format_frames(e.frames_without_groundtruth)}; "
                f"ground truth outside the estimate's range: {len(e.frames_outside_estimate)} frame(s)."
            )
            if r.estimated_on:
                lines.append(f"  - note: its run.json says it was estimated on `{r.estimated_on}`.")
        lines.append("")
        for p in plots.get(seq, []):
            background = next((r.case.label for r in rs if r.hypothesis_errors), None)
            note = f" Background: errors of the hypotheses in hypotheses.h5 of {background}." if background else ""
            lines += [f"![{_md(seq)}: pose error over time]({p.name})", "", f"Pose error over time.{note}", ""]
    return "\n".join(lines).rstrip() + "\n"


def _write_errors_csv(path: Path, report: EvalReport) -> None:
    idx = joint_indices(report.joints)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["configuration", "sequence", "frame", "time", "status", "source", "joints", "error_cm",
                    *(f"{KEYPOINT_NAMES[k]}_cm" for k in idx), "arm_error_cm", "arm_swapped_cm",
                    "facing_right"])  # fmt: skip
        for r in report.cases:
            e = r.errors
            for i in range(len(e)):
                scored = bool(np.isfinite(e.error_cm[i]))
                arm = (e.arm_error_cm[i], e.arm_swapped_error_cm[i])
                numbers = (e.error_cm[i], *e.keypoint_error_cm[i][list(idx)], *arm)
                values = [repr(float(v)) if scored else "" for v in numbers]
                facing = str(int(e.facing_right[i])) if scored else ""
                status = "scored" if scored else "missing"
                time = repr(float(e.time[i])) if np.isfinite(e.time[i]) else ""
                w.writerow([r.case.label, r.sequence, int(e.frame[i]), time, status, e.source[i], report.joints,
                            *values, facing])  # fmt: skip
            for fr in e.frames_without_groundtruth:
                blank = [""] * (len(idx) + 4)
                w.writerow([r.case.label, r.sequence, int(fr), "", "no_groundtruth", "", report.joints, *blank])


def _times_dict(t: RunTimes | None) -> dict | None:
    if t is None:
        return None
    return {"seconds_per_frame": t.seconds_per_frame, "stage_seconds": t.stage_seconds, "frames": t.frames}


def _summary_json(report: EvalReport, files: list[Path]) -> dict:
    def top_k(curves, n_frames):
        return {s: {"frames": n_frames.get(s, 0), "error_cm": {str(k): v for k, v in per_k.items()}}
                for s, per_k in curves.items()}  # fmt: skip

    return {
        "command_line": report.command_line,
        "correct_cm": report.correct_cm,
        "joints": report.joints,
        "joint_names": [KEYPOINT_NAMES[i] for i in joint_indices(report.joints)],
        "configurations": {
            k: {
                "summary": report.overall[k].to_dict(),
                "time_per_frame": _times_dict(report.times[k]),
                "best_of_top_k": top_k(*report.top_k[k]),
            }
            for k in report.labels
        },
        "cases": [
            {
                "configuration": r.case.label,
                "sequence": r.sequence,
                "seq_dir": str(r.case.seq_dir.resolve()),
                "pred_dir": str(r.case.pred_dir.resolve()),
                "summary": r.summary.to_dict(),
                "missing_frames": [int(f) for f in r.errors.missing_frames],
                "frames_without_groundtruth": [int(f) for f in r.errors.frames_without_groundtruth],
                "frames_outside_estimate": len(r.errors.frames_outside_estimate),
                "time_per_frame": _times_dict(r.times),
                "best_of_top_k": top_k(r.top_k, r.top_k_frames),
            }
            for r in report.cases
        ],
        "files": [p.name for p in files],
    }


def _write_report(report: EvalReport, plots: bool, progress) -> None:
    out = report.out_dir
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MvposeError(f"cannot create the report folder {out}: {exc}") from None
    images = _write_plots(report, progress) if plots else {}
    files = [p for ps in images.values() for p in ps]
    _write_errors_csv(out / "errors.csv", report)
    (out / "report.md").write_text(_report_markdown(report, images), encoding="utf-8")
    files = [out / "report.md", out / "errors.csv", out / "summary.json", *files]
    (out / "summary.json").write_text(json.dumps(_summary_json(report, files), indent=2), encoding="utf-8")
    report.files = files
