"""The PAPF baseline (§4.3) over a sequence folder, writing the results folder of ``mvpose estimate``.

Per frame: the pre-processing of §3.3 (:class:`mvpose.preprocess.foreground_features.Preprocessor`,
the cascade's settings; its tracking prior is the filter's previous estimate), then one
:meth:`mvpose.baseline.papf.PAPFTracker.step` whose likelihood is the shape term of eq. 9
(:func:`mvpose.estimate.rendering_verification.verify_by_rendering`, σ = its default) on that
frame's library-scale edge features.  A frame where no camera sees the subject is a prediction
(:meth:`PAPFTracker.predict`).  The filter starts from the ground-truth pose (person 0) of the
first frame of the range, as in the paper.

Library scale.  The features are made at the exemplars' scale (px/m); without a library it is
the default of :class:`mvpose.library.library_config.ExemplarConfig` (60 px/m), with one the
library's own; nothing else of the library is used.

Results folder (as :func:`mvpose.estimate.run_estimate.estimate_sequence`): ``poses.csv`` (the
estimate per frame, ``source`` = :data:`PAPF_SOURCE`), ``poses.trc``, ``poses.json``,
``run.json`` (configuration, diffusion covariance and its source, per-frame and mean seconds)
and ``hypotheses.h5``: per frame ``frames/<000123>/pose (N, 13), root (N, 3), score (N,)`` the
final particles ranked by log-likelihood (eq. 9), best first, plus ``weight (N,)``,
``estimate_pose (13,)``, ``estimate_root (3,)`` and attributes (found, estimate log-likelihood,
β and survival per layer, timings).  The folder is a :class:`mvpose.export.results_folder.ResultsFolder`
like the cascade's: frames are appended whole as they finish, and the pose files are rewritten now and then
and on an interrupt; ``resume`` restores the filter from the last finished frame (and feeds the finished
frames to the background model again), so a resumed run reproduces an uninterrupted one exactly.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mvpose import __version__
from mvpose.baseline.papf import (
    DEFAULT_MOTION_SECONDS,
    DEFAULT_MOTION_SEEDS,
    DOF_NAMES,
    N_DOF,
    PAPFConfig,
    PAPFTracker,
    default_diffusion_covariance,
    diffusion_covariance_from_motion,
)
from mvpose.body.body_model import N_ANGLES, BodyModel, load_body_model
from mvpose.errors import MvposeError

if TYPE_CHECKING:
    from mvpose.estimate.estimate_config import PreprocessConfig

FORMAT = "mvpose.papf_hypotheses/1"
#: The pose files of a running PAPF are rewritten about this often (s), as the cascade's.
CHECKPOINT_SECONDS = 20.0
#: ``source`` of the rows of poses.csv.
PAPF_SOURCE = "papf"
STAGES = ("preprocess", "likelihood", "filter")


@dataclass
class PAPFFrame:
    """The filter's output for one frame (particles ranked by score, best first)."""

    frame: int
    found: bool
    pose: np.ndarray  # (N, 13) rad
    root: np.ndarray  # (N, 3) m
    score: np.ndarray  # (N,) log p(O | π, x), eq. 9 (NaN after a prediction)
    weight: np.ndarray  # (N,)
    estimate_pose: np.ndarray  # (13,)
    estimate_root: np.ndarray  # (3,)
    estimate_log_likelihood: float
    spread_cm: float = float("nan")
    betas: list[float] = field(default_factory=list)
    survival: list[float] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)


@dataclass
class PAPFReport:
    """Summary of a run, with the fields of :class:`mvpose.estimate.run_estimate.EstimateReport`."""

    out_dir: Path
    n_frames: int
    n_found: int
    seconds_per_frame: float
    stage_seconds: dict[str, float] = field(default_factory=dict)
    resumed_frames: int = 0
    mode: str = "papf"


def exact_edge_features(feature):
    """:class:`EdgeFeatures` of a camera's features with the image DT recomputed from their edges (px).

    :func:`mvpose.render.edges.distance_transform` is exact and the same on every call, so the particle
    filter's resampling, and so a run, is reproducible whatever produced ``feature.dt``.
    """
    from mvpose.estimate.rendering_verification import EdgeFeatures
    from mvpose.render.edges import distance_transform

    edges = np.asarray(feature.edges)
    dt = distance_transform(edges) if (edges != 0).any() else np.asarray(feature.dt, np.float32)
    return EdgeFeatures(feature.camera, edges, dt, tuple(int(v) for v in feature.roi))


def rendering_log_likelihood(model: BodyModel, features, *, mesh=None, n_threads: int = 1):
    """``fn(poses (N, 13), roots (N, 3)) -> (N,)`` log p_S(O | π, x) of eq. 9 for one frame's camera features.

    ``features``: the frame's :class:`CameraFeatures` (or EdgeFeatures) of the cameras that see the
    subject; their DTs are recomputed reproducibly (:func:`exact_edge_features`).
    """
    from mvpose.estimate.rendering_verification import verify_by_rendering

    feats = [exact_edge_features(f) for f in features]

    def log_likelihood(poses: np.ndarray, roots: np.ndarray) -> np.ndarray:
        v = verify_by_rendering(model, poses, roots, None, feats, k_keep=len(poses), mesh=mesh, n_threads=n_threads)
        return v.shape_log_likelihood

    return log_likelihood


def _bvh_clips(motion_bvh: Path, model: BodyModel) -> tuple[list, str]:
    """Retargeted takes of a BVH file, or of the training split of a folder (as ``mvpose train``)."""
    from mvpose.motion.bvh import read_bvh
    from mvpose.motion.retarget import retarget_bvh
    from mvpose.motion.takes import split_takes

    path = Path(motion_bvh)
    if path.is_dir():
        takes = split_takes(path)[1]
        if not takes:
            raise MvposeError(f"{path}: no training take (all takes are in benchmark styles); see mvpose.motion.takes")
        what = f"bvh:{path.resolve()} (training split, {len(takes)} takes)"
    elif path.is_file():
        takes, what = [path], f"bvh:{path.resolve()}"
    else:
        raise MvposeError(f"motion BVH {path} does not exist; pass a .bvh file or a folder of takes")
    return [retarget_bvh(read_bvh(p), model) for p in takes], what


def _diffusion_source(motion_bvh, frame_rate: float) -> str:
    if motion_bvh is None:
        seeds = ",".join(str(s) for s in DEFAULT_MOTION_SEEDS)
        return f"procedural:seeds={seeds}:{DEFAULT_MOTION_SECONDS:g}s@{frame_rate:g}fps"
    p = Path(motion_bvh)
    return f"bvh:{p.resolve()}@{frame_rate:g}fps"


def _library_scale(library) -> tuple[float, str]:
    from mvpose.library.library_config import ExemplarConfig

    if library is None:
        return float(ExemplarConfig().scale_px_per_m), "default (ExemplarConfig.scale_px_per_m)"
    from mvpose.library.build import open_library

    lib = open_library(library)
    ex = lib.config.get("exemplars", {})
    return float(ExemplarConfig(**ex).scale_px_per_m), f"library {Path(library).resolve()}"


def _initial_pose(seq, first: int) -> tuple[np.ndarray, np.ndarray]:
    from mvpose.sequence.pose_table import read_pose_table

    if seq.groundtruth_path is None:
        raise MvposeError(
            f"{seq.path}: no groundtruth.csv; the PAPF baseline (§4.3) starts from the ground-truth pose of the "
            "first frame. Add a groundtruth.csv with the subject (person 0) at that frame, or use the cascade "
            "(`mvpose estimate` without --method papf)"
        )
    gt = read_pose_table(seq.groundtruth_path)
    rows = np.flatnonzero((gt.frame == first) & (gt.person == 0))
    rows = [r for r in rows if np.isfinite(gt.pose[r]).all() and np.isfinite(gt.root[r]).all()]
    if not rows:
        raise MvposeError(
            f"{seq.groundtruth_path}: no pose of the subject (person 0) at frame {first}, the first frame of the "
            "range; the PAPF starts from it. Choose a first frame that has one (--frames A:B)"
        )
    return gt.pose[rows[0]].copy(), gt.root[rows[0]].copy()


def _fill_frame(g, r: PAPFFrame) -> None:
    """Write frame ``r`` into the (new) group ``g``."""
    g["pose"] = np.asarray(r.pose, np.float64).reshape(-1, N_ANGLES)
    g["root"] = np.asarray(r.root, np.float64).reshape(-1, 3)
    g["score"] = np.asarray(r.score, np.float64)
    g["weight"] = np.asarray(r.weight, np.float64)
    g["estimate_pose"] = np.asarray(r.estimate_pose, np.float64)
    g["estimate_root"] = np.asarray(r.estimate_root, np.float64)
    g.attrs["found"] = bool(r.found)
    g.attrs["estimate_log_likelihood"] = float(r.estimate_log_likelihood)
    g.attrs["spread_cm"] = float(r.spread_cm)
    g.attrs["betas"] = json.dumps(r.betas)
    g.attrs["survival"] = json.dumps(r.survival)
    g.attrs["timings"] = json.dumps(r.timings)
    g.attrs["counts"] = json.dumps({"particles": len(r.score), "layers": len(r.betas)})


def _read_frame(g, frame: int) -> PAPFFrame:
    return PAPFFrame(
        frame=frame,
        found=bool(g.attrs["found"]),
        pose=g["pose"][()],
        root=g["root"][()],
        score=g["score"][()],
        weight=g["weight"][()],
        estimate_pose=g["estimate_pose"][()],
        estimate_root=g["estimate_root"][()],
        estimate_log_likelihood=float(g.attrs["estimate_log_likelihood"]),
        spread_cm=float(g.attrs["spread_cm"]),
        betas=json.loads(g.attrs["betas"]),
        survival=json.loads(g.attrs["survival"]),
        timings=json.loads(g.attrs["timings"]),
    )


def _run_settings(config: PAPFConfig, preprocess, library_scale: float, diffusion_source: str) -> dict:
    """What a run's finished frames depend on besides the sequence and the first frame (a resumed run keeps it)."""
    return {
        "config": config.to_dict(),
        "preprocess": dataclasses.asdict(preprocess),
        "library_scale": float(library_scale),
        "diffusion_source": diffusion_source,
    }


def _pose_table(results: list[PAPFFrame], frame_rate: float, model: BodyModel):
    from mvpose.body.kinematics import keypoints
    from mvpose.sequence.pose_table import PoseTable

    n = len(results)
    pose = np.array([r.estimate_pose for r in results]).reshape(n, N_ANGLES)
    root = np.array([r.estimate_root for r in results]).reshape(n, 3)
    kp = keypoints(model, pose, root) if n else np.zeros((0, 8, 3))
    frames = np.array([r.frame for r in results], dtype=np.int64)
    return PoseTable(
        frame=frames,
        time=frames / frame_rate,
        person=np.zeros(n, dtype=np.int64),
        pose=pose,
        root=root,
        keypoints=kp,
        log_likelihood=np.array([r.estimate_log_likelihood for r in results], dtype=np.float64),
        rank=np.zeros(n, dtype=np.int64),
        source=np.array([PAPF_SOURCE] * n, dtype=str),
    )


def estimate_sequence_papf(
    seq_dir: str | Path,
    out_dir: str | Path,
    *,
    config: PAPFConfig | None = None,
    library: str | Path | None = None,
    motion_bvh: str | Path | None = None,
    frames: tuple[int, int | None] | None = None,
    resume: bool = False,
    progress: Callable[[int, int, PAPFFrame | None], None] | None = None,
    preprocess: PreprocessConfig | None = None,
    n_jobs: int = 1,
    checkpoint_seconds: float | None = CHECKPOINT_SECONDS,
) -> PAPFReport:
    """Track the subject of ``seq_dir`` over ``frames`` with the PAPF baseline and write the results folder.

    ``config``: :class:`PAPFConfig` (default: §4.3's 4 layers × 200 particles).  ``library``: optional
    library file whose exemplar scale (px/m) the features are made at (default 60 px/m).
    ``motion_bvh``: a BVH take or a folder of takes (its training split) for the diffusion covariance;
    default: the built-in procedural motion (:func:`default_diffusion_covariance`).  ``frames``:
    (start, stop) 0-based, stop exclusive or None.  ``resume``: continue the run in ``out_dir`` (refused with
    other settings, another sequence or another first frame).  ``progress(done, total, frame_result_or_None)``
    after each frame.  ``preprocess``: the cascade's :class:`mvpose.estimate.estimate_config.PreprocessConfig`
    (default: the paper's).  ``n_jobs``: threads over cameras in the likelihood (results do not depend on it).
    ``checkpoint_seconds``: how often the pose files are rewritten while the run goes on (None: at the end only).
    An interrupt writes the pose files of the finished frames and raises
    :class:`~mvpose.export.errors.RunInterrupted`.
    """
    from mvpose.estimate.estimate_config import PreprocessConfig
    from mvpose.export.results_folder import ResultsFolder, RunIdentity
    from mvpose.preprocess.blobs import BlobCriteria
    from mvpose.preprocess.foreground_features import Preprocessor
    from mvpose.render.body_mesh import BodyMesh
    from mvpose.sequence.sequence_folder import open_sequence, sequence_identity

    config = config or PAPFConfig()
    preprocess = preprocess or PreprocessConfig()
    out = Path(out_dir)
    ResultsFolder.refuse_existing(out, resume)
    model = load_body_model()
    start = time.perf_counter()
    seq = open_sequence(seq_dir, frames=frames)
    with seq:
        todo = list(seq.frames)
        first = todo[0]
        init_pose, init_root = _initial_pose(seq, first)
        library_scale, scale_source = _library_scale(library)
        diffusion_source = _diffusion_source(motion_bvh, seq.frame_rate)
        identity = RunIdentity(
            "papf",
            _run_settings(config, preprocess, library_scale, diffusion_source),
            sequence_identity(seq),
            first,
            str(Path(seq_dir).resolve()),
        )
        started = resume and ResultsFolder.has_finished_frames(out)
        if not started:  # before any file is written, so that a failure here leaves no half-made run behind
            if motion_bvh is None:
                covariance = default_diffusion_covariance(seq.frame_rate)
                diffusion_detail = diffusion_source
            else:
                clips, diffusion_detail = _bvh_clips(Path(motion_bvh), model)
                covariance = diffusion_covariance_from_motion(clips, seq.frame_rate)
        criteria = BlobCriteria.for_upper_body(preprocess.h_torso_cm / 100.0)
        pre = Preprocessor.from_sequence(
            seq,
            library_scale,
            frame_rate=seq.frame_rate,
            criteria=criteria,
            voxel_size=preprocess.voxel_size_m,
        )
        with ResultsFolder.open(out, identity, resume=resume) as folder:
            h5 = folder.h5
            if started:
                if "diffusion_covariance" not in h5:
                    raise MvposeError(f"{out / 'hypotheses.h5'} lacks the diffusion covariance; choose another --out")
                covariance = np.asarray(h5["diffusion_covariance"][()], dtype=np.float64)
                diffusion_detail = str(h5.attrs.get("diffusion_detail", diffusion_source))
            else:
                with folder.writing():
                    h5.attrs["format"] = FORMAT
                    h5.attrs["diffusion_detail"] = diffusion_detail
                    if "diffusion_covariance" in h5:
                        del h5["diffusion_covariance"]
                    h5["diffusion_covariance"] = covariance
                    h5.flush()
            stored = folder.finished_frames()
            done: dict[int, PAPFFrame] = {}
            for f in todo:  # the finished frames must be a prefix of the range (the filter is recursive)
                if f not in stored:
                    break
                done[f] = _read_frame(stored[f], f)
            later = sorted(f for f in stored if f not in done and f >= first)
            if later and later[0] < todo[-1] + 1:
                raise MvposeError(
                    f"{out / 'hypotheses.h5'} holds frames {later[:5]}{'...' if len(later) > 5 else ''} after a gap in "
                    f"the range [{todo[0]}, {todo[-1] + 1}); the filter cannot continue from them. Choose another --out"
                )

            tracker = PAPFTracker(model, config, covariance)
            tracker.initialise(init_pose, init_root)
            if done:
                last = done[max(done)]
                tracker.set_state(
                    np.column_stack([last.pose, last.root]),
                    last.weight,
                    last.score,
                    last.estimate_pose,
                    last.estimate_root,
                )
            mesh = BodyMesh.from_model(model, 12, 16)
            results = dict(done)

            def finish(complete: bool) -> PAPFReport:
                return _finish_papf(
                    folder, seq, todo, results, done, model, config, preprocess, covariance, diffusion_detail,
                    library_scale, scale_source, start, complete,
                )  # fmt: skip

            prior_root = np.asarray(init_root, dtype=np.float64)
            try:
                for i, (f, images) in enumerate(seq.iter_frames()):
                    if f in done:
                        # Keep the adaptive background model (and the subject mask it is kept from learning)
                        # where an uninterrupted run would have it: the same pre-processing with the same prior.
                        pre.prior_xy = prior_root[:2].copy()
                        pre.process(f, images)
                        prior_root = np.asarray(done[f].estimate_root, dtype=np.float64)
                        r = None
                    else:
                        r = _track_frame(f, images, pre, tracker, model, mesh, config, n_jobs)
                        folder.write_frame(f, lambda g, r=r: _fill_frame(g, r))
                        results[f] = r
                        folder.checkpoint(lambda: finish(False), checkpoint_seconds)
                    if progress is not None:
                        progress(i + 1, len(todo), r)
            except BaseException as exc:
                folder.keep_unfinished(exc, len(results), len(todo), lambda: finish(False))
                raise
            return finish(True)


def _finish_papf(
    folder, seq, todo, results, done, model, config, preprocess, covariance, diffusion_detail, library_scale,
    scale_source, start, complete,
) -> PAPFReport:  # fmt: skip
    """The pose files and run.json of the frames finished so far (all of them when ``complete``)."""
    ordered = [results[f] for f in todo if f in results]
    if ordered:
        table = _pose_table(ordered, seq.frame_rate, model)
        folder.write_pose_files("poses", table, seq.frame_rate, model)
    computed = [r for r in ordered if r.frame not in done]
    stage_seconds = {s: float(np.mean([r.timings.get(s, 0.0) for r in computed])) if computed else 0.0 for s in STAGES}
    frame_seconds = {str(r.frame): float(r.timings.get("total", 0.0)) for r in ordered}
    per_frame = [r.timings.get("total", 0.0) for r in computed]
    n_found = int(sum(r.found for r in ordered))
    sigma = np.sqrt(np.diag(covariance))
    run = {
        "mvpose_version": __version__,
        "python": platform.python_version(),
        "complete": bool(complete),
        "sequence": str(Path(seq.path).resolve()),
        "method": "papf",
        "mode": "PAPF baseline (§4.3; Deutscher & Reid 2005, hierarchical partitioned annealing)",
        "source_column": PAPF_SOURCE,
        "config": config.to_dict(),
        "layers": [
            {"partition": spec, "dofs": [DOF_NAMES[i] for i in d], "diffusion_scale": scale}
            for spec, d, scale in zip(config.partitions, config.partition_dofs(), config.diffusion_scale, strict=True)
        ],
        "preprocess": dataclasses.asdict(preprocess),
        "library_scale_px_per_m": library_scale,
        "library_scale_source": scale_source,
        "initialisation": {"frame": todo[0], "from": "groundtruth.csv, person 0"},
        "diffusion": {
            "source": diffusion_detail,
            "sigma_per_frame": {
                name: (float(np.degrees(s)) if k < N_ANGLES else float(s))
                for k, (name, s) in enumerate(zip(DOF_NAMES, sigma, strict=True))
            },
            "sigma_units": "deg for angles, m for the root",
            "covariance": np.asarray(covariance).reshape(N_DOF, N_DOF).tolist(),
            "covariance_sha256": hashlib.sha256(np.ascontiguousarray(covariance).tobytes()).hexdigest(),
        },
        "frames": {
            "first": todo[0],
            "count": len(ordered),
            "requested": len(todo),
            "found": n_found,
            "resumed": len(done),
            "computed": len(computed),
        },
        "seconds_per_frame": float(np.mean(per_frame)) if per_frame else 0.0,
        "seconds_per_frame_mean_by_stage": stage_seconds,
        "frame_seconds": frame_seconds,
        "wall_seconds": time.perf_counter() - start,
    }
    folder.write_run_json(run)
    return PAPFReport(folder.path, len(ordered), n_found, run["seconds_per_frame"], stage_seconds, len(done))


def _track_frame(f, images, pre, tracker: PAPFTracker, model, mesh, config: PAPFConfig, n_jobs: int) -> PAPFFrame:
    t0 = time.perf_counter()
    # The filter's previous estimate is the tracking prior of the subject-blob selection (§3.3).
    pre.prior_xy = np.asarray(tracker.estimate[1][:2], dtype=np.float64).copy()
    ff = pre.process(f, images)
    t1 = time.perf_counter()
    feats = [cf for cf in ff.cameras if cf is not None]
    rng = np.random.default_rng([config.seed, f])
    spent = [0.0]
    if ff.found and feats:
        fn = rendering_log_likelihood(model, feats, mesh=mesh, n_threads=n_jobs)

        def timed(poses, roots):
            t = time.perf_counter()
            ll = fn(poses, roots)
            spent[0] += time.perf_counter() - t
            return ll

        pose, root, ll = tracker.step(timed, rng)
        found = True
    else:
        pose, root, ll = tracker.predict(rng)
        found = False
    t2 = time.perf_counter()
    step = tracker.last_step
    return PAPFFrame(
        frame=f,
        found=found,
        pose=tracker.states[:, :N_ANGLES].copy(),
        root=tracker.states[:, N_ANGLES:].copy(),
        score=tracker.log_likelihood.copy(),
        weight=tracker.weights.copy(),
        estimate_pose=np.asarray(pose, np.float64).copy(),
        estimate_root=np.asarray(root, np.float64).copy(),
        estimate_log_likelihood=float(ll),
        spread_cm=float(step.spread_cm),
        betas=[float(L.beta) for L in step.layers],
        survival=[float(L.survival) for L in step.layers],
        # Disjoint stages that sum to the total: eq. 9 renders, and the rest of the filter (resampling, diffusion, β).
        timings={"preprocess": t1 - t0, "likelihood": spent[0], "filter": t2 - t1 - spent[0], "total": t2 - t0},
    )


__all__ = [
    "PAPF_SOURCE",
    "PAPFFrame",
    "PAPFReport",
    "estimate_sequence_papf",
    "exact_edge_features",
    "rendering_log_likelihood",
]
