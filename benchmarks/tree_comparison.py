"""Fig. 9 (§4.1): hybrid appearance-clustered exemplar tree vs joint-angle hierarchical k-means tree.

Builds both trees from one library preset (or reuses them from the work folder), simulates a sequence (or
takes ``--seq``), runs :func:`mvpose.evaluate.tree_comparison.compare_trees` and writes into ``--out``:
``fig9_tree_comparison.png`` (Fig. 9 a and b), ``tree_comparison.md`` (tables, command line, times) and
``tree_comparison.json`` (every number, per view too).

    .venv/bin/python benchmarks/tree_comparison.py --out reports/fig9
    .venv/bin/python benchmarks/tree_comparison.py --library-config configs/library/standard.toml \\
        --work out/fig9-standard --out out/fig9-standard/results
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TREES = ("hybrid", "kmeans")


def _frames(text: str) -> tuple[int, int | None]:
    """'START:STOP' (STOP may be empty) or 'N' (the first N frames)."""
    try:
        if ":" in text:
            a, b = text.split(":", 1)
            start, stop = int(a or 0), (int(b) if b else None)
        else:
            start, stop = 0, int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--frames must be START:STOP or N, got {text!r}") from None
    if start < 0 or (stop is not None and stop <= start):
        raise argparse.ArgumentTypeError(f"--frames: need 0 <= START < STOP, got {text!r}")
    return start, stop


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def parse_args(argv=None) -> argparse.Namespace:
    from mvpose.evaluate.tree_comparison import DEFAULT_TOP_N

    ap = argparse.ArgumentParser(
        description="Reproduce Fig. 9 (§4.1): correct 3D pose hypotheses of the hybrid vs the k-means exemplar tree.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    ap.add_argument("--library-config", type=Path, default=ROOT / "configs/library/tiny.toml", help="library preset")
    ap.add_argument(
        "--work", type=Path, default=ROOT / "out/fig9", help="folder for the two libraries and the simulated sequence"
    )
    ap.add_argument(
        "--seq", type=Path, default=None, help="sequence folder with groundtruth.csv (None: simulate --sim-config)"
    )
    ap.add_argument("--sim-config", type=Path, default=ROOT / "configs/sim/smoke.toml", help="preset to simulate")
    ap.add_argument(
        "--estimate-config", type=Path, default=ROOT / "configs/estimate/paper.toml", help="pre-processing, matching"
    )
    ap.add_argument("--frames", type=_frames, default=None, help="START:STOP or N (the first N frames); None: all")
    ap.add_argument("--top-n", type=_ints, default=DEFAULT_TOP_N, help="numbers of top exemplars N")
    ap.add_argument("--thresholds", type=_floats, default=(10.0, 15.0, 20.0), help="'correct' thresholds (cm)")
    ap.add_argument("-j", "--jobs", type=int, default=1, help="threads (library build, matching)")
    ap.add_argument("--out", type=Path, default=None, help="results folder (None: WORK/results)")
    return ap.parse_args(argv)


def _build_libraries(args) -> tuple[dict[str, Path], dict[str, float]]:
    import dataclasses

    from mvpose.library.build import build_library
    from mvpose.library.library_config import load_library_config

    config = load_library_config(args.library_config)
    paths, seconds = {}, {}
    for method in TREES:
        path = args.work / f"{config.name}_{method}.h5"
        paths[method] = path
        if path.is_file():
            print(f"reusing {path}", flush=True)
            continue
        print(f"building the {method} tree of preset {config.name!r} into {path} ...", flush=True)
        t = time.perf_counter()
        cfg = dataclasses.replace(config, tree=dataclasses.replace(config.tree, method=method))
        report = build_library(cfg, path, n_jobs=args.jobs)
        seconds[f"build:{method}"] = time.perf_counter() - t
        print(f"  {report.n_poses} poses, levels {report.level_sizes}, {seconds[f'build:{method}']:.1f} s", flush=True)
    return paths, seconds


def _sequence(args) -> tuple[Path, dict[str, float]]:
    if args.seq is not None:
        return args.seq, {}
    from mvpose.simulate.sim_config import load_simulation_config
    from mvpose.simulate.simulator import simulate

    config = load_simulation_config(args.sim_config)
    t = time.perf_counter()
    summaries = simulate(config, args.work / "sim")
    s = summaries[0]
    print(f"sequence {s.path} ({'reused' if s.skipped else f'simulated, {s.n_frames} frames'})", flush=True)
    return s.path, ({} if s.skipped else {"simulate": time.perf_counter() - t})


def _rel(path: Path) -> str:
    """``path`` relative to the repository when it lies inside it (reports stay machine-independent)."""
    try:
        return str(Path(path).resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


def _fmt(x: float, digits: int = 2) -> str:
    return "–" if not math.isfinite(float(x)) else f"{float(x):.{digits}f}"


def write_markdown(path: Path, result, *, command: str, seq: Path, seconds: dict[str, float], args) -> Path:
    """tree_comparison.md: Fig. 9's numbers as tables, with the command line and the times."""
    first, second = result.trees[0], result.trees[1]
    lines = [
        "# Fig. 9 (§4.1): hybrid vs joint-angle k-means exemplar tree",
        "",
        f"Library preset `{args.library_config.name}`; sequence `{_rel(seq)}`; {result.n_views} views "
        f"(frame × camera) with features"
        + (
            f"; frames without a subject: {list(result.frames_without_features)}"
            if result.frames_without_features
            else ""
        )
        + ".",
        "",
        "Per view: hierarchical matching (§3.4.3) with each tree and the same thresholds; the matched leaves ranked "
        "by posterior (−O_L in the untrained fallback), each leaf once; the poses Π_s of the N best leaves turned "
        "into world poses (camera-relative ψt + azimuth, as pose selection does) **at the ground-truth root** (so "
        "only the tree's quality counts, not localisation); eq. 7 against the ground truth (the actor's body, "
        "generic model for the hypotheses). Means over all views.",
        "",
        "| tree | level sizes | survival rule of the matching | mean matched leaves per view |",
        "| --- | --- | --- | --- |",
    ]
    for ti, t in enumerate(result.trees):
        sizes = " / ".join(str(s) for s in result.level_sizes[ti])
        rule = result.matching[ti] if result.matching else "?"
        lines.append(f"| {t} | {sizes} | {rule} | {result.matched_leaves[ti].mean():.1f} |")
    ext = result.extracted
    for ci, th in enumerate(result.thresholds_cm):
        c = result.correct(ci)
        ratio, norm = result.ratio(ci), result.normalised_ratio(ci)
        tag = " (the paper's)" if ci == 0 else ""
        lines += [
            "",
            f"## Correct = eq. 7 < {th:g} cm{tag}",
            "",
            f"| N | correct {first} | correct {second} | ratio {first}/{second} | extracted {first} | "
            f"extracted {second} | normalised ratio |",
            "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        ]
        for k, n in enumerate(result.top_n):
            lines.append(
                f"| {n} | {_fmt(c[0, k])} | {_fmt(c[1, k])} | {_fmt(ratio[k])} | {_fmt(ext[0, k], 1)} | "
                f"{_fmt(ext[1, k], 1)} | {_fmt(norm[k])} |"
            )
    best = result.to_dict()["mean"]
    lines += [
        "",
        "## Smallest eq. 7 error among the top-N leaves' poses (cm, mean over views)",
        "",
        f"| N | {first} | {second} |",
        "| ---: | ---: | ---: |",
    ]
    for k, n in enumerate(result.top_n):
        a, b = best[first]["best_error_cm"][k], best[second]["best_error_cm"][k]
        lines.append(
            f"| {n} | {_fmt(a if a is not None else math.nan, 1)} | {_fmt(b if b is not None else math.nan, 1)} |"
        )
    lines += ["", "## Run", "", "```", command, "```", ""]
    lines += ["| part | seconds |", "| --- | ---: |"]
    lines += [f"| {k} | {v:.1f} |" for k, v in {**seconds, **result.seconds}.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv=None) -> dict[str, Path]:
    """Run the benchmark; returns the paths written ({"png", "md", "json"})."""
    args = parse_args(argv)
    t0 = time.perf_counter()
    from mvpose.estimate.estimate_config import load_estimate_config
    from mvpose.evaluate.tree_comparison import compare_trees
    from mvpose.evaluate.tree_plots import plot_tree_comparison

    args.work.mkdir(parents=True, exist_ok=True)
    out = args.out or args.work / "results"
    out.mkdir(parents=True, exist_ok=True)
    libraries, seconds = _build_libraries(args)
    seq, sim_seconds = _sequence(args)
    seconds.update(sim_seconds)
    config = load_estimate_config(args.estimate_config)

    def progress(done: int, total: int, frame: int) -> None:
        print(f"  frame {frame}: {done}/{total}", flush=True)

    print(f"comparing the trees on {seq} ...", flush=True)
    result = compare_trees(
        seq,
        libraries,
        config,
        frames=args.frames,
        top_n=args.top_n,
        thresholds_cm=args.thresholds,
        n_jobs=args.jobs,
        progress=progress,
    )
    seconds["script"] = time.perf_counter() - t0
    given = list(sys.argv[1:] if argv is None else argv)
    command = shlex.join([".venv/bin/python", "benchmarks/tree_comparison.py", *given])
    paths = {
        "png": plot_tree_comparison(result, out / "fig9_tree_comparison.png"),
        "md": write_markdown(out / "tree_comparison.md", result, command=command, seq=seq, seconds=seconds, args=args),
        "json": result.write_json(
            out / "tree_comparison.json",
            command=command,
            sequence=_rel(seq),
            libraries=[_rel(p) for p in libraries.values()],
            run_seconds=seconds,
        ),
    }
    c, r = result.correct(0), result.ratio(0)
    print(f"N        {'  '.join(f'{n:>7d}' for n in result.top_n)}")
    for ti, t in enumerate(result.trees):
        print(f"{t:<8} {'  '.join(f'{v:7.2f}' for v in c[ti])}")
    print(f"ratio    {'  '.join(f'{v:7.2f}' for v in r)}")
    print(f"wrote {', '.join(str(p) for p in paths.values())} in {seconds['script']:.1f} s")
    return paths


if __name__ == "__main__":
    main()
