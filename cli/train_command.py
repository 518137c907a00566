"""``mvpose train``: learn the matching likelihoods, pose-selection PDFs and transition model of a library."""

from __future__ import annotations

import time
from pathlib import Path

import click
from mvpose_cli.errors import user_errors
from mvpose_cli.progress import StepProgress


@click.command("train")
@click.option(
    "--library",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="The library file (from `mvpose build-library`); the models are written into it unless --out is given.",
)
@click.option(
    "--seqs",
    required=True,
    multiple=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Labelled training sequence folder (with groundtruth.csv); repeat, or list several after one --seqs.",
)
@click.argument("more_seqs", nargs=-1, type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--motion-bvh",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    default=None,
    help="Folder of BVH takes; its training split (not the benchmark styles) adds to the transition model.",
)
@click.option(
    "--frame-rate", type=click.FloatRange(min=0.0, min_open=True), default=None, help="Transition model rate (Hz)."
)
@click.option("--max-frames", type=click.IntRange(min=1), default=20, show_default=True, help="Frames per sequence.")
@click.option(
    "--max-survivors",
    type=click.IntRange(min=1),
    default=30000,
    show_default=True,
    help="Candidates kept per tree level while collecting the incorrect detections for the eq. 6 PDFs.",
)
@click.option("--plots", type=click.Path(file_okay=False, path_type=Path), default=None, help="Write PNG plots here.")
@click.option(
    "--out",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write a separate model file (tied to this library) instead of rewriting the library file.",
)
@user_errors
def train_command(
    library: Path,
    seqs: tuple[Path, ...],
    more_seqs: tuple[Path, ...],
    motion_bvh: Path | None,
    frame_rate: float | None,
    max_frames: int,
    max_survivors: int,
    plots: Path | None,
    out: Path | None,
) -> None:
    """Train the probability models of a library (§3.4.3, §3.5, §3.7).

    From the labelled sequences: the tree-level matching likelihoods and
    thresholds τ_l (eq. 5) and the pose-selection PDFs (eq. 6), on at most
    --max-frames frames per sequence; the transition model (eq. 17) from the
    subject's ground truth plus, with --motion-bvh, the training split of the
    BVH takes, at --frame-rate (default: the sequences' rate).

    Trains on exactly the --seqs given: keep training and test sequences
    disjoint yourself (leave-one-out over the benchmark, as the paper did).

    \b
    Example:
      mvpose train --library out/tiny.h5 --seqs out/sim/seq01 out/sim/seq02 --plots out/plots
    """
    from mvpose.train.train import train_models

    all_seqs = list(seqs) + list(more_seqs)
    if plots is not None:
        from mvpose.train.model_plots import _pyplot

        _pyplot()  # fail before training when matplotlib is missing
    progress = StepProgress()
    start = time.perf_counter()
    try:
        report = train_models(
            library, all_seqs, motion_bvh=motion_bvh, frame_rate=frame_rate, max_frames=max_frames,
            max_survivors=max_survivors, out=out, progress=progress,
        )  # fmt: skip
    finally:
        progress.close()
    elapsed = time.perf_counter() - start
    p = report.provenance
    m = report.models
    click.echo(f"models written to {report.path} in {elapsed:.1f} s")
    click.echo(
        f"  labelled images: {report.n_images} from {sum(report.frames_used.values())} frames of "
        f"{len(all_seqs)} sequence(s) ({sum(report.frames_skipped.values())} frames skipped)"
    )
    counts = " | ".join(f"L{i + 1}: {c[0]}+ / {c[1] + c[2]}-" for i, c in enumerate(p["matching_counts"]))
    click.echo(f"  matching likelihoods: {counts}; tau = " + ", ".join(f"{t:.3g}" for t in m.matching.tau_trained))
    sc = p["selection_counts"]
    fitted = int((m.selection.counts > 0).sum())
    click.echo(
        f"  selection PDFs: {sc['positive']} correct, {sc['negative']} incorrect observations; "
        f"{fitted}/{m.selection.counts.size} first-level ancestors with their own fit"
    )
    click.echo(
        f"  transition model: {p['transition_frames']} frames ({p['transition_pairs']} pairs) at "
        f"{p['frame_rate']:g} fps, {len(p['takes'])} BVH take(s)"
    )
    click.echo("  time: " + ", ".join(f"{k} {v:.1f} s" for k, v in report.seconds.items()))
    if plots is not None:
        from mvpose.train.model_plots import write_plots

        paths = write_plots(report.models, report.selection_observations, plots)
        click.echo("  plots: " + ", ".join(str(q) for q in paths))
