"""``mvpose estimate``: stream a sequence through the single-frame cascade and write the results folder.

Results folder (DESIGN.md): ``poses.csv`` (best single-frame pose per frame,
``source = detection``), ``poses.trc`` (Pose2Sim/OpenSim markers), ``poses.json``,
``hypotheses.h5`` (per frame the ranked final hypotheses, so later stages and
re-runs need not redo matching) and ``run.json`` (configuration, library
identity, versions, per-stage times like Table 4, frame counts).  Frames are
appended to ``hypotheses.h5`` as they finish; ``resume`` continues an
interrupted run from the frames already there.
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpose import __version__
from mvpose.errors import MvposeError
from mvpose.estimate.estimate_config import EstimateConfig
from mvpose.estimate.single_frame import STAGES, FrameResult, SingleFramePipeline

#: Hypotheses kept per frame in hypotheses.h5.
KEEP_HYPOTHESES = 100


@dataclass
class EstimateReport:
    out_dir: Path
    n_frames: int
    n_found: int
    seconds_per_frame: float
    stage_seconds: dict[str, float] = field(default_factory=dict)
    resumed_frames: int = 0


def _write_frame(h5, r: FrameResult) -> None:
    g = h5.require_group("frames").create_group(f"{r.frame:06d}")
    k = min(KEEP_HYPOTHESES, len(r.score))
    g["pose"] = np.asarray(r.pose[:k], np.float64).reshape(-1, 13)
    g["root"] = np.asarray(r.root[:k], np.float64).reshape(-1, 3)
    g["score"] = np.asarray(r.score[:k], np.float64)
    for stage, (pose, root) in r.stages.items():
        sg = g.create_group(f"stage_{stage}")
        sg["pose"] = np.asarray(pose, np.float64).reshape(-1, 13)
        sg["root"] = np.asarray(root, np.float64).reshape(-1, 3)
    g.attrs["found"] = bool(r.found)
    g.attrs["counts"] = json.dumps(r.counts)
    g.attrs["timings"] = json.dumps(r.timings)
    h5.flush()


def _read_frames(h5) -> dict[int, FrameResult]:
    out = {}
    for name, g in h5.get("frames", {}).items():
        stages = {k[len("stage_") :]: (g[k]["pose"][()], g[k]["root"][()]) for k in g if k.startswith("stage_")}
        out[int(name)] = FrameResult(
            int(name),
            bool(g.attrs["found"]),
            g["pose"][()],
            g["root"][()],
            g["score"][()],
            json.loads(g.attrs["counts"]),
            json.loads(g.attrs["timings"]),
            stages,
        )
    return out


def best_of_top_k_errors(hypotheses_path, groundtruth_path, ks=(1, 10, 50, 100), model=None) -> dict:
    """Fig. 10's measure: per stage and K, the mean over frames of the smallest eq. 7 error (cm) among the top K.

    Returns {stage: {K: mean error}}; frames without hypotheses at a stage are left out of that stage's mean.
    """
    import h5py

    from mvpose.body.body_model import load_body_model
    from mvpose.body.kinematics import keypoints
    from mvpose.sequence.pose_table import read_pose_table

    model = model or load_body_model()
    gt = read_pose_table(groundtruth_path)
    subject = gt.person == 0
    gt_kp = {int(f): kp for f, kp in zip(gt.frame[subject], gt.keypoints[subject], strict=True)}
    errors: dict[str, dict[int, list[float]]] = {}
    with h5py.File(hypotheses_path, "r") as h5:
        for name, g in h5.get("frames", {}).items():
            f = int(name)
            if f not in gt_kp:
                continue
            for key in g:
                if not key.startswith("stage_"):
                    continue
                pose, root = g[key]["pose"][()], g[key]["root"][()]
                if len(pose) == 0:
                    continue
                d = 100 * np.linalg.norm(keypoints(model, pose, root) - gt_kp[f], axis=2).mean(axis=1)
                per_k = errors.setdefault(key[len("stage_") :], {k: [] for k in ks})
                for k in ks:
                    per_k[k].append(float(d[:k].min()))
    return {stage: {k: float(np.mean(v)) for k, v in per_k.items() if v} for stage, per_k in errors.items()}


def _pose_table(results: list[FrameResult], frame_rate: float, pipeline: SingleFramePipeline):
    from mvpose.sequence.pose_table import PoseTable

    n = len(results)
    pose = np.full((n, 13), np.nan)
    root = np.full((n, 3), np.nan)
    kp = np.full((n, 8, 3), np.nan)
    ll = np.full(n, np.nan)
    rank = np.full(n, -1)
    source = np.array([""] * n, dtype=object)
    for i, r in enumerate(results):
        best = r.best
        if best is None:
            continue
        pose[i], root[i], ll[i] = best
        kp[i] = pipeline.keypoints(best[0], best[1])[0]
        rank[i] = 0
        source[i] = "detection"
    frames = np.array([r.frame for r in results], dtype=np.int64)
    return PoseTable(
        frame=frames,
        time=frames / frame_rate,
        person=np.where(rank >= 0, 0, -1),
        pose=pose,
        root=root,
        keypoints=kp,
        log_likelihood=ll,
        rank=rank,
        source=source.astype(str),
    )


def estimate_sequence(
    seq_dir: str | Path,
    library: str | Path,
    out_dir: str | Path,
    *,
    config: EstimateConfig | None = None,
    frames: tuple[int, int | None] | None = None,
    resume: bool = False,
    n_jobs: int = 1,
    progress: Callable[[int, int, FrameResult | None], None] | None = None,
) -> EstimateReport:
    """Run the cascade over ``frames`` of the sequence at ``seq_dir`` and write the results folder ``out_dir``."""
    import h5py

    from mvpose.export.json_export import write_poses_json
    from mvpose.export.trc import write_trc
    from mvpose.sequence.pose_table import write_pose_table
    from mvpose.sequence.sequence_folder import open_sequence

    config = config or EstimateConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    hyp_path = out / "hypotheses.h5"
    if hyp_path.exists() and not resume:
        raise MvposeError(
            f"{out} already holds results (hypotheses.h5); pass --resume to continue, or choose another --out"
        )
    seq = open_sequence(seq_dir, frames=frames)
    start = time.perf_counter()
    with seq:
        pipeline = SingleFramePipeline(library, seq, config, n_jobs=n_jobs)
        todo = list(seq.frames)
        with h5py.File(hyp_path, "a") as h5:
            done = _read_frames(h5) if resume else {}
            resumed = len([f for f in todo if f in done])
            results = dict(done)
            for i, (f, images) in enumerate(seq.iter_frames()):
                if f in done:
                    r = None
                else:
                    r = pipeline.process(f, images)
                    _write_frame(h5, r)
                    results[f] = r
                if progress is not None:
                    progress(i + 1, len(todo), r)
        ordered = [results[f] for f in todo]
        table = _pose_table(ordered, seq.frame_rate, pipeline)
        write_pose_table(out / "poses.csv", table)
        write_trc(out / "poses.trc", table, seq.frame_rate)
        write_poses_json(out / "poses.json", table, frame_rate=seq.frame_rate)
        computed = [r for f, r in results.items() if f in todo and f not in done]
        stage_seconds = {
            s: float(np.mean([r.timings.get(s, 0.0) for r in computed])) if computed else 0.0 for s in STAGES
        }
        elapsed = time.perf_counter() - start
        n_found = int(sum(1 for r in ordered if r.best is not None))
        run = {
            "mvpose_version": __version__,
            "python": platform.python_version(),
            "sequence": str(Path(seq_dir).resolve()),
            "library": str(Path(library).resolve()),
            "library_identity": pipeline.library.attrs.get("identity_fingerprint"),
            "library_content_sha256": pipeline.library.attrs.get("content_sha256"),
            "config": config.to_dict(),
            "mode": "detections-only (single-frame cascade, §3.3–3.6.3)",
            "frames": {
                "first": todo[0] if todo else None,
                "count": len(todo),
                "found": n_found,
                "resumed": resumed,
                "computed": len(computed),
            },
            "seconds_per_frame_mean_by_stage": stage_seconds,
            "seconds_per_frame": float(sum(stage_seconds.values())),
            "wall_seconds": elapsed,
            "counts_mean_by_stage": {
                s: float(np.mean([r.counts.get(s, 0) for r in computed])) if computed else 0.0 for s in STAGES
            },
        }
        (out / "run.json").write_text(json.dumps(run, indent=2))
    return EstimateReport(out, len(todo), n_found, run["seconds_per_frame"], stage_seconds, resumed)
