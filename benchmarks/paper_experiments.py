"""The paper's experiments (§4) on platform-12: Table 1, Table 2, Table 4 and Figs. 10 and 13, from scratch.

Steps (each resumes: what is finished is kept and skipped on a rerun):

1. the platform-12 sequences (``mvpose simulate`` with configs/sim/platform12.toml; mocap-driven when the
   BVH takes are available), unless ``--platform`` names existing ones;
2. the library (configs/library/<preset>.toml), unless ``--library`` names one;
3. k-fold training: the sequences are split into ``--folds`` folds; for the sequences of fold i the models
   are trained on ``--train-per-fold`` sequences of the other folds (plus the training split of the BVH
   takes for the transition model), so no test sequence is ever trained on (the paper used leave-one-out;
   k-fold keeps the run inside its time budget);
4. per test sequence, in parallel (joblib): the full system (S + T, detections + predictions), S with
   predictions and S detections only (both reusing the full run's detections: same library and detection
   settings, so only rendering verification onwards differs), and the PAPF baseline (§4.3);
5. ``mvpose eval`` over everything → ``<out>/report.md``, plus ``table1.md``, ``table2.md``, ``table4.md``
   and the plots in ``<out>``; the per-run folders go under ``<work>/runs``.

``make bench-paper`` runs all 12 sequences; ``make bench-paper-fast`` 3 sequences and fewer frames.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED_BVH = ROOT.parent / "shared" / "data" / "mocap-bandai-namco" / "bvh"
#: (label, mode) of the cascade's configurations in Table 1's order; PAPF last.
CONFIGS = (
    ("S+T, det.+pred.", "full"),
    ("S, det.+pred.", "shape-predictions"),
    ("S, det. only", "shape-detections"),
)
PAPF_LABEL = "PAPF"
DETECTION_STAGES = ("matching", "selection", "exemplar_verification")


def _recorded_argv(argv: list[str]) -> list[str]:
    """The arguments as the report records them: a ``--motion-bvh`` folder outside the repository is written
    ``BVHDIR`` (the motion-capture takes sit beside a checkout, not in it; reports/README.md says which)."""
    out = list(argv)
    for i, arg in enumerate(out[:-1]):
        if arg == "--motion-bvh" and not Path(out[i + 1]).resolve().is_relative_to(ROOT):
            out[i + 1] = "BVHDIR"
    return out


def _log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _bvh(args) -> Path | None:
    if args.no_motion_bvh:
        return None
    return args.motion_bvh if args.motion_bvh is not None else (SHARED_BVH if SHARED_BVH.is_dir() else None)


def _platform(args, work: Path) -> list[Path]:
    from mvpose.simulate.sim_config import load_simulation_config
    from mvpose.simulate.simulator import simulate

    if args.platform is not None:
        root = args.platform
    else:
        root = work / "platform12"
        cfg = load_simulation_config(ROOT / "configs" / "sim" / "platform12.toml")
        bvh = _bvh(args)
        _log(f"simulating platform-12 into {root} ({'mocap' if bvh else 'procedural'} motion)")
        simulate(cfg, root, motion_bvh=bvh, n_jobs=args.jobs)
    seqs = sorted(p for p in root.iterdir() if (p / "groundtruth.csv").is_file())
    if not seqs:
        sys.exit(f"no sequences with groundtruth.csv under {root}")
    return seqs


def _library(args, work: Path) -> Path:
    if args.library is not None:
        return args.library
    from mvpose.library.build import build_library
    from mvpose.library.library_config import load_library_config

    path = work / f"{args.library_preset}.h5"
    if not path.is_file():
        _log(f"building the {args.library_preset} library into {path}")
        build_library(load_library_config(ROOT / "configs" / "library" / f"{args.library_preset}.toml"), path,
                      n_jobs=args.jobs)  # fmt: skip
    return path


def _folds(seqs: list[Path], k: int) -> list[list[Path]]:
    k = max(1, min(k, len(seqs)))
    return [seqs[i::k] for i in range(k)]


def _train_fold(args, library: Path, fold: int, test: list[Path], train: list[Path], work: Path) -> Path:
    from mvpose.library.build import open_library
    from mvpose.train.train import train_models

    path = work / f"fold{fold}.h5"
    if path.is_file() and open_library(path).has("models"):
        return path
    shutil.copy(library, path)
    bvh = _bvh(args)
    _log(f"fold {fold}: training on {[p.name for p in train]} (+BVH: {bool(bvh)}) for {[p.name for p in test]}")
    train_models(path, train, motion_bvh=bvh, max_frames=args.train_frames)
    return path


def _done(out: Path, n_frames: int) -> bool:
    run = out / "run.json"
    return run.is_file() and json.loads(run.read_text())["frames"]["count"] >= n_frames


def _run_sequence(seq: Path, library: Path, runs: Path, frames: tuple[int, int], preset: Path) -> dict:
    """All configurations of Table 1 on one sequence (one joblib task; single-threaded kernels)."""
    import dataclasses

    import numba

    numba.set_num_threads(1)
    from mvpose.baseline.run_papf import estimate_sequence_papf
    from mvpose.estimate.estimate_config import load_estimate_config
    from mvpose.estimate.run_estimate import estimate_sequence
    from mvpose.sequence.pose_table import read_pose_table

    base = load_estimate_config(preset)
    n = frames[1] - frames[0]
    # Whom to follow in multi-person scenes: the subject's floor position at the first frame (the PAPF gets
    # its whole first pose; this is the root's x, y only).
    gt = read_pose_table(seq / "groundtruth.csv")
    first_row = (gt.person == 0) & (gt.frame == frames[0])
    start_xy = tuple(gt.root[first_row][0, :2]) if first_row.any() else None
    seconds = {}
    first = None
    for label, mode in CONFIGS:
        out = runs / seq.name / mode
        t = time.perf_counter()
        if not _done(out, n):
            estimate_sequence(
                seq, library, out, config=dataclasses.replace(base, mode=mode), frames=frames,
                resume=(out / "hypotheses.h5").is_file(), detections_from=first,
                texture_figures=(mode == "full"), start_xy=start_xy,
            )  # fmt: skip
        seconds[label] = time.perf_counter() - t
        first = first or out
    out = runs / seq.name / "papf"
    t = time.perf_counter()
    if not _done(out, n):
        estimate_sequence_papf(seq, out, library=library, frames=frames, resume=(out / "hypotheses.h5").is_file())
    seconds[PAPF_LABEL] = time.perf_counter() - t
    return {"sequence": seq.name, "seconds": seconds}


def _tables(report, out: Path, meta: dict) -> None:
    """table1.md, table2.md, table4.md from the evaluation (Table 1's, 2's and 4's forms)."""
    from mvpose.evaluate.pose_errors import KEYPOINT_LABELS

    labels = [lab for lab, _ in CONFIGS] + [PAPF_LABEL]
    ov = report.overall
    full = ov[labels[0]].mean_cm
    lines = [
        "# Table 1 — mean pose error (eq. 7, cm) over the platform-12 test sequences",
        "",
        meta["setup"],
        "",
        "| configuration | mean (cm) | std (cm) | < 10 cm | frames scored | missing | time/frame (s) | paper (cm) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    paper = {labels[0]: "9.5", labels[1]: "10.3", labels[2]: "10.7", PAPF_LABEL: "14.4"}
    t_full = report.times.get(labels[0])
    detect = sum(t_full.stage_seconds.get(k, 0.0) for k in DETECTION_STAGES) if t_full is not None else 0.0
    for lab in labels:
        s = ov[lab]
        t = report.times.get(lab)
        # The S-only runs reuse the full run's detections: count those stages in their time per frame.
        extra = detect if lab in (labels[1], labels[2]) else 0.0
        tpf = f"{t.seconds_per_frame + extra:.2f}" if t is not None else "—"
        lines.append(
            f"| {lab} | {s.mean_cm:.2f} | {s.std_cm:.2f} | {100 * s.fraction_below:.0f} % | {s.n_scored} | "
            f"{s.n_missing} | {tpf} | {paper[lab]} |"
        )
    lines += ["", f"PAPF / full system: {ov[PAPF_LABEL].mean_cm / full:.2f}× (the paper: 1.52×).", ""]
    lines += ["## Per sequence (mean cm)", "", "| sequence | " + " | ".join(labels) + " |",
              "| --- |" + " ---: |" * len(labels)]  # fmt: skip
    by = {(c.case.label, c.sequence): c.summary.mean_cm for c in report.cases}
    for seq in sorted({c.sequence for c in report.cases}):
        lines.append(f"| {seq} | " + " | ".join(f"{by.get((lab, seq), float('nan')):.2f}" for lab in labels) + " |")
    (out / "table1.md").write_text("\n".join(lines) + "\n")

    lines = ["# Table 2 — mean error per keypoint (cm)", "", meta["setup"], ""]
    lines += ["| configuration | " + " | ".join(KEYPOINT_LABELS) + " |", "| --- |" + " ---: |" * len(KEYPOINT_LABELS)]
    for lab in labels:
        kp = ov[lab].keypoint_mean_cm
        lines.append(f"| {lab} | " + " | ".join(f"{v:.2f}" for v in kp) + " |")
    (out / "table2.md").write_text("\n".join(lines) + "\n")

    lines = ["# Table 4 — time per frame by stage (s, mean over the test frames)", "", meta["setup"], ""]
    stages = sorted({k for lab in labels if report.times.get(lab) for k in report.times[lab].stage_seconds})
    lines += ["| configuration | " + " | ".join(stages) + " | total |", "| --- |" + " ---: |" * (len(stages) + 1)]
    for lab in labels:
        t = report.times.get(lab)
        if t is None:
            continue
        lines.append(f"| {lab} | " + " | ".join(f"{t.stage_seconds.get(s, 0.0):.3f}" for s in stages)
                     + f" | {t.seconds_per_frame:.3f} |")  # fmt: skip
    lines += [
        "",
        "The S-only configurations reuse the full run's detections (matching, selection and exemplar verification",
        "show 0 there); their cost per frame is the full run's detection stages plus their own, as Table 1 counts it.",
    ]
    (out / "table4.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "reports", help="report folder (tables, plots)")
    ap.add_argument("--work", type=Path, default=ROOT / "out" / "paper", help="sequences, libraries, runs")
    ap.add_argument("--platform", type=Path, default=None, help="existing platform-12 folder (else simulated)")
    ap.add_argument("--library", type=Path, default=None, help="existing library (else built)")
    ap.add_argument("--library-preset", default="standard", choices=("tiny", "standard", "paper"))
    ap.add_argument("--preset", default="fast", help="estimate preset under configs/estimate/")
    ap.add_argument("--sequences", type=int, default=12, help="first N sequences")
    ap.add_argument("--frames", default="0:60", help="frame range A:B of every sequence")
    ap.add_argument("--folds", type=int, default=3)
    ap.add_argument("--train-per-fold", type=int, default=2, help="training sequences per fold")
    ap.add_argument("--train-frames", type=int, default=10, help="frames per training sequence")
    ap.add_argument("--motion-bvh", type=Path, default=None, help="BVH folder (default: ../shared's when present)")
    ap.add_argument("--no-motion-bvh", action="store_true", help="train the transition model on ground truth only")
    ap.add_argument("-j", "--jobs", type=int, default=2)
    args = ap.parse_args()
    a, b = (int(v) for v in args.frames.split(":"))
    started = time.perf_counter()
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    all_seqs = _platform(args, work)
    seqs = all_seqs[: args.sequences]
    library = _library(args, work)
    folds = _folds(seqs, args.folds)
    libs = {}
    for i, test in enumerate(folds):
        others = [s for s in all_seqs if s not in test]
        train = others[i * args.train_per_fold % max(1, len(others)) :][: args.train_per_fold]
        if len(train) < args.train_per_fold:
            train = others[: args.train_per_fold]
        lib = _train_fold(args, library, i, test, train, work)
        for s in test:
            libs[s] = (lib, [p.name for p in train])
    preset = ROOT / "configs" / "estimate" / f"{args.preset}.toml"
    _log(f"running {len(seqs)} sequences × ({len(CONFIGS)} configurations + PAPF), frames {a}:{b}, {args.jobs} jobs")
    from joblib import Parallel, delayed

    runs = work / "runs"
    results = Parallel(n_jobs=args.jobs, verbose=0)(
        delayed(_run_sequence)(s, libs[s][0], runs, (a, b), preset) for s in seqs
    )
    for r in results:
        _log(f"{r['sequence']}: " + ", ".join(f"{k} {v:.0f} s" for k, v in r["seconds"].items()))

    from mvpose.evaluate.eval_report import evaluate

    pairs = []
    for s in seqs:
        for label, mode in CONFIGS:
            pairs.append((runs / s.name / mode, s, label))
        pairs.append((runs / s.name / "papf", s, PAPF_LABEL))
    command = "python benchmarks/paper_experiments.py " + " ".join(shlex.quote(x) for x in _recorded_argv(sys.argv[1:]))
    report = evaluate(pairs, args.out, command_line=command)
    setup = (
        f"Setup: {len(seqs)} platform-12 sequences ({seqs[0].parent}), frames {a}:{b} of each, library "
        f"`{Path(library).name}` ({args.library_preset if args.library is None else 'given'}), estimate preset "
        f"`{args.preset}`, {len(folds)}-fold training ({args.train_per_fold} sequences × {args.train_frames} frames "
        f"per fold + BVH training takes), PAPF 4 layers × 200 particles initialised from the ground truth; "
        f"{args.jobs} sequences in parallel on {os.cpu_count()} cores; whole run {time.perf_counter() - started:.0f} s."
    )
    _tables(report, args.out, {"setup": setup, "folds": {s.name: libs[s][1] for s in seqs}})
    (args.out / "folds.json").write_text(json.dumps({s.name: libs[s][1] for s in seqs}, indent=2))
    print((args.out / "table1.md").read_text())
    _log(f"done in {time.perf_counter() - started:.0f} s -> {args.out}")


if __name__ == "__main__":
    main()
