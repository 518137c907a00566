"""``mvpose estimate``: 3D upper-body poses for every frame of a sequence folder."""

from __future__ import annotations

import time
from pathlib import Path

import click
from mvpose_cli.errors import sigterm_as_interrupt, user_errors
from mvpose_cli.progress import StepProgress


class FrameRange(click.ParamType):
    """``A:B`` (end exclusive), ``A:`` or ``:B``: a range of 0-based frame indices."""

    name = "A:B"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        text = str(value)
        if ":" not in text:
            self.fail(f"{text!r} is not a frame range; write A:B (end exclusive), A: or :B", param, ctx)
        a, b = text.split(":", 1)
        try:
            start = int(a) if a.strip() else 0
            stop = int(b) if b.strip() else None
        except ValueError:
            self.fail(f"{text!r}: frame numbers must be integers", param, ctx)
        if start < 0 or (stop is not None and stop <= start):
            self.fail(f"{text!r}: need 0 <= A < B", param, ctx)
        return (start, stop)


@click.command("estimate")
@click.option(
    "--seq",
    "seq_dir",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Sequence folder (calibration.toml, videos/ or images/, optional background/).",
)
@click.option(
    "--library",
    default=None,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Library file from `mvpose build-library` (trained with `mvpose train` for best results). Required "
    "for --method cascade; for papf it only sets the feature scale.",
)
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Results folder: poses.csv, poses.trc, poses.json, hypotheses.h5, run.json.",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help=(
        "Estimate configuration (default: the paper's values, configs/estimate/paper.toml).  Faster presets: "
        "configs/estimate/balanced.toml (the paper's K values, a pruned tree traversal) and fast.toml (with the "
        "arm search and the body adaptation)."
    ),
)
@click.option("--frames", type=FrameRange(), default=None, help="Frame range A:B (0-based, end exclusive).")
@click.option(
    "--mode",
    type=click.Choice(["full", "shape-predictions", "shape-detections", "detections-only"]),
    default=None,
    help="What the system uses (Table 1): full = shape + texture, detections + predictions (default); "
    "shape-predictions = shape, detections + predictions; shape-detections = shape, detections only. "
    "All three end in the List Viterbi; detections-only (= --detections-only) stops after the single-frame "
    "cascade. Overrides the configuration's `mode`.",
)
@click.option(
    "--detections-only",
    is_flag=True,
    help="The single-frame cascade alone (§3.3-3.6.3: no temporal integration, predictions or texture): "
    "poses.csv/.trc/.json hold the best single-frame pose of each frame. Same as --mode detections-only.",
)
@click.option(
    "--method",
    type=click.Choice(["cascade", "papf"]),
    default="cascade",
    show_default=True,
    help="cascade = this system (the paper's method); papf = the baseline of §4.3, a hierarchical partitioned "
    "annealed particle filter initialised from the ground truth of the first frame (needs groundtruth.csv). "
    "With papf, --config is a PAPF file (configs/baseline/papf.toml).",
)
@click.option(
    "--motion-bvh",
    type=click.Path(exists=True, path_type=Path),
    default=None,
    help="papf only: BVH file or folder (training split) for the diffusion covariance (default: procedural motion).",
)
@click.option(
    "--detections-from",
    type=click.Path(exists=True, path_type=Path),
    default=None,
    help="Reuse the detections (after exemplar verification) stored by an earlier run's OUT on this sequence with "
    "the same library and detection settings: only rendering verification onwards runs. How the modes of "
    "Table 1 share one matching pass.",
)
@click.option(
    "--keypoints2d",
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    default=None,
    metavar="DIR",
    help="Per-camera 2D detections of SEQ in OpenPose's JSON layout (DIR/<camera>_json/*.json, skeletons "
    "BLAZEPOSE, BODY_25, COCO_17, HALPE_26), used as an extra cue: their triangulated poses join the "
    "hypotheses and a robust reprojection term joins rendering verification (settings: [keypoints] of "
    "--config). Without it the system is the paper's.",
)
@click.option(
    "--body",
    "body_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    metavar="FILE",
    help="Body TOML to estimate with instead of the generic body (e.g. OUT/body.toml of an earlier run of the "
    "same subject; docs/body_adaptation.md); the preset's body adaptation is then skipped. The library keeps its "
    "own body for matching.",
)
@click.option(
    "--start-xy",
    type=(float, float),
    default=None,
    metavar="X Y",
    help="World floor position (m) of the subject at the first frame: with several people in view it picks "
    "whom to follow.",
)
@click.option(
    "--texture-figures",
    is_flag=True,
    help="Mode full: also write texture_views.png (Fig. 7) and texture_progression.png (Fig. 8) into OUT.",
)
@click.option("--resume", is_flag=True, help="Continue an interrupted run in OUT, keeping its finished frames.")
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Threads for the cameras and candidates of every stage; with 2 or more the next frame is also "
    "decoded, pre-processed and matched while this one finishes (results do not depend on it).",
)
@user_errors
def estimate_command(
    seq_dir: Path,
    library: Path,
    out_dir: Path,
    config_path: Path | None,
    frames: tuple[int, int | None] | None,
    mode: str | None,
    detections_only: bool,
    method: str,
    motion_bvh: Path | None,
    detections_from: Path | None,
    start_xy: tuple[float, float] | None,
    keypoints2d: Path | None,
    body_path: Path | None,
    texture_figures: bool,
    resume: bool,
    jobs: int,
) -> None:
    """Recover the 3D upper-body pose in every frame of SEQ (the paper's whole system, Fig. 1).

    Per frame: foreground and volume carving, hierarchical exemplar matching in
    each camera, pose selection (eq. 6), exemplar verification across cameras
    (eq. 8), rendering verification (eq. 9, shape and, once learned, texture)
    of the detections and of the predictions from the previous frame, local
    optimisation (eqs. 10–15); then the List Viterbi over the last T frames
    (eq. 16), predictions for the next frame (Kalman + inverse kinematics) and
    the texture model update (eqs. 18–19).

    OUT gets poses.csv/.trc/.json (best whole trajectory), poses_online.csv/.trc
    (the on-line estimate per frame), poses_single_frame.csv, hypotheses.h5
    (hypotheses, K best trajectories, texture model) and run.json (timings).
    With --detections-only the temporal stages are skipped and poses.* hold the
    best single-frame pose per frame.
    Frames are written as they finish; --resume continues an interrupted run
    (Ctrl-C, SIGTERM, a full disk) with the same result as a run never stopped.

    With fast.toml (its [body_adaptation]) the run first estimates the frames with the generic body into
    OUT/body_first_pass/; where the subject holds both arms raised there, it fits the body's shoulder width and
    arm length to those frames (OUT/body.toml) and estimates with it; otherwise it keeps the generic body and
    starts from the first pass's frames (docs/body_adaptation.md). --body FILE gives the body instead.

    \b
    Examples:
      mvpose estimate --seq out/sim/smoke --library out/tiny.h5 --out out/est --frames 0:10
      mvpose estimate --seq SEQ --library lib.h5 --out out/s-det --mode shape-detections
      mvpose estimate --seq SEQ --library lib.h5 --out out/single --detections-only
      mvpose estimate --seq SEQ --out out/papf --method papf --config configs/baseline/papf.toml
    """
    if detections_only:
        if mode not in (None, "detections-only"):
            raise click.UsageError(f"--detections-only and --mode {mode} contradict each other; give one of them")
        mode = "detections-only"
    start = time.perf_counter()
    bar = StepProgress(unit="frames")
    try:
        with sigterm_as_interrupt():
            if method == "papf":
                from mvpose.baseline.papf import load_papf_config
                from mvpose.baseline.run_papf import estimate_sequence_papf

                if mode is not None:
                    raise click.UsageError("--mode selects a configuration of the cascade; it does not apply to papf")
                if keypoints2d is not None:
                    raise click.UsageError("--keypoints2d is a cue of the cascade; it does not apply to papf")
                if body_path is not None:
                    raise click.UsageError("--body is for --method cascade; papf tracks with the generic body")
                report = estimate_sequence_papf(
                    seq_dir,
                    out_dir,
                    config=load_papf_config(config_path),
                    library=library,
                    motion_bvh=motion_bvh,
                    frames=frames,
                    resume=resume,
                    n_jobs=jobs,
                    progress=lambda i, n, _r: bar("tracking (papf)", i, n),
                )
            else:
                from dataclasses import replace

                from mvpose.estimate.estimate_config import load_estimate_config
                from mvpose.estimate.run_estimate import estimate_sequence

                if library is None:
                    raise click.UsageError(
                        "--library is required with --method cascade (build one: mvpose build-library)"
                    )
                if motion_bvh is not None:
                    raise click.UsageError(
                        "--motion-bvh is for --method papf; the cascade's motion model comes from train"
                    )
                config = load_estimate_config(config_path)
                if mode is not None:
                    config = replace(config, mode=mode)
                report = estimate_sequence(
                    seq_dir,
                    library,
                    out_dir,
                    config=config,
                    frames=frames,
                    resume=resume,
                    n_jobs=jobs,
                    progress=lambda i, n, _r: bar("estimating", i, n),
                    texture_figures=texture_figures,
                    detections_from=detections_from,
                    start_xy=start_xy,
                    keypoints2d=keypoints2d,
                    body=body_path,
                    body_progress=lambda step, i, n: bar(
                        f"body adaptation: {step}", i, n, "evaluations" if step == "fit" else None
                    ),
                )
    finally:
        bar.close()
    elapsed = time.perf_counter() - start
    body = getattr(report, "body", None)
    taken = int((body or {}).get("frames_from_first_pass", 0))
    resumed = report.resumed_frames - taken
    origin = [f"{resumed} resumed"] if resumed or not taken else []
    if taken:
        origin.append(f"{taken} from the body adaptation's first pass")
    per_frame = getattr(report, "wall_seconds_per_frame", 0.0) or report.seconds_per_frame
    in_all = f" ({elapsed / report.n_frames:.2f} s per frame in all)" if body and report.n_frames else ""
    click.echo(
        f"[{report.mode}] {report.n_frames} frames ({', '.join(origin)}), subject found in {report.n_found}; "
        f"{elapsed:.1f} s{in_all}, {per_frame:.2f} s per frame estimated -> {report.out_dir}"
    )
    if body and body.get("source") == "generic":
        click.echo(f"  body adaptation kept the generic body: {body['reason']}")
    if body and body.get("source") == "adapted":
        sig = body.get("significance") or {}
        if sig and not sig.get("kept", True):
            fitted = ", ".join(f"{k} {v:.3f}" for k, v in body.get("fitted_scales", {}).items())
            t = "inf" if sig.get("t") is None else f"{sig['t']:.2f}"
            click.echo(
                f"  body adaptation kept the generic body: the fitted one ({fitted}) explained "
                f"{sig['frames_better']} of {sig['frames']} calibration frames better, by {sig['mean_gain_px']:.3f} "
                f"px on average, not significantly (t = {t} < {sig['critical']:.2f}); {body['seconds']:.1f} s"
            )
        else:
            scales = ", ".join(f"{k} {v:.3f}" for k, v in body["scales"].items())
            dropped = {k: v for k, v in body.get("fitted_scales", {}).items() if abs(v - body["scales"][k]) > 1e-9}
            if dropped:
                scales += "; fitted but not applied: " + ", ".join(f"{k} {v:.3f}" for k, v in dropped.items())
            click.echo(
                f"  body adapted to the subject ({scales}): eq. 9 chamfer of {len(body['calibration_frames'])} "
                f"calibration frames {body['chamfer_start_px']:.3f} -> {body['chamfer_end_px']:.3f} px, "
                f"{body['seconds']:.1f} s; {report.out_dir}/body.toml"
            )
    flagged = getattr(report, "flagged_frames", ())
    if flagged:
        shown = ", ".join(str(f) for f in flagged[:10]) + (" ..." if len(flagged) > 10 else "")
        click.echo(
            f"warning: {len(flagged)} of {report.n_frames} frames looked implausible to the pre-processing "
            f"(frames {shown}): the footage may have defeated the segmentation there; the reasons are in "
            f"{report.out_dir}/run.json (preprocess_health)",
            err=True,
        )
    ahead = method != "papf" and jobs > 1
    overlap = " (the next frame is prepared while this one finishes, so they overlap)" if ahead else ""
    click.echo(f"  per stage (s/frame){overlap}: " + ", ".join(f"{k} {v:.3f}" for k, v in report.stage_seconds.items()))
