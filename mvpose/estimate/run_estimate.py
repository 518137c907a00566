"""``mvpose estimate``: stream a sequence through the whole system of the paper and write the results folder.

Per frame (Fig. 1): the single-frame cascade (§3.3–3.6.3), whose rendering
verification also scores the predictions made at the previous frame (§3.7) and,
once a texture model exists, adds its likelihood (§3.8); then temporal
integration: the ranked hypotheses become a trellis frame, the List Viterbi
gives the K_traj best trajectories over the last T frames, the best one's
newest pose is the on-line estimate, predictions for the next frame are drawn
from the trajectories, and the texture model is updated from the best
trajectory's pose.  ``mode`` (Table 1) selects what is used:

- ``shape-detections``: shape likelihood, detections only;
- ``shape-predictions``: shape likelihood, detections + predictions;
- ``full``: shape + texture, detections + predictions (the paper's whole system);
- ``detections-only``: the single-frame cascade alone (no temporal integration, predictions or texture):
  ``poses.*`` hold the best single-frame pose per frame and there is no on-line estimate.

Results folder (docs/contracts.md, :mod:`mvpose.export.results_folder`): ``poses.csv`` / ``poses.trc`` /
``poses.json`` — the best whole trajectory over the sequence (the final answer); ``poses_online.csv`` /
``poses_online.trc`` — the on-line estimate (best trajectory at each frame's newest pose, what a live system
would report); ``poses_single_frame.csv`` — the best single-frame hypothesis per frame (no temporal
integration); ``hypotheses.h5`` — per frame the trellis nodes (pose, root, score, source, optimised), the
stage-wise ranked hypotheses (Fig. 10), the K best trajectories over the window with their scores (Fig. 14),
and the texture model; ``run.json`` — configuration, library identity, versions, per-stage times (Table 4),
frame counts.

Resume.  Frames are written to ``hypotheses.h5`` as they finish, and the pose files are rewritten every
:data:`CHECKPOINT_SECONDS` or so, so a run stopped in any way leaves a readable folder; an interrupt (Ctrl-C,
SIGTERM) also writes them before it ends.  ``resume`` continues such a run exactly where it stopped: the
result is the same, bit for bit, as a run that was never stopped.  Everything a frame depends on from the
frames before it is rebuilt: the finished frames are decoded and pre-processed again (the background models,
the tracking prior and the protected regions of §3.3 are the state of the pre-processor; nothing else of a
frame's detections carries over), their stored hypotheses are replayed into the trellis (trajectories and the
on-line estimates follow), predictions are drawn with the per-frame seeds, and the texture model is restored
as it was after the last finished frame (``hypotheses.h5`` keeps it in two slots, so the one a finished frame
needs is never being overwritten).

The run is four steps: :meth:`_CascadeRun.replay` (a finished frame), :meth:`_CascadeRun.resume_texture`
(once, before the first computed frame), :meth:`_CascadeRun.step` (a computed frame) and
:meth:`_CascadeRun.finish` (the pose files and run.json, also for an unfinished run).
"""

from __future__ import annotations

import contextlib
import json
import math
import platform
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from mvpose import __version__
from mvpose.errors import MvposeError
from mvpose.estimate.estimate_config import EstimateConfig
from mvpose.estimate.frames_ahead import FramesAhead, parallel_kernels_threadsafe
from mvpose.estimate.single_frame import STAGES, FrameResult, SingleFramePipeline
from mvpose.export.errors import RunInterrupted
from mvpose.export.results_folder import BODY_TOML, HYPOTHESES, ResultsFolder, RunIdentity, UncheckedResumeWarning

#: Stages of temporal integration and texture adaptation timed per frame (Table 4).
TEMPORAL_STAGES = ("temporal_integration", "prediction", "texture")
ALL_STAGES = STAGES + TEMPORAL_STAGES
MODES = {
    "shape-detections": "S, detections only (Table 1)",
    "shape-predictions": "S, detections + predictions (Table 1)",
    "full": "S + T, detections + predictions (Table 1, the full system)",
    "detections-only": "the single-frame cascade alone (§3.3-3.6.3): the best single-frame pose per frame",
}
#: The mode that runs no temporal stage.
SINGLE_FRAME_MODE = "detections-only"
#: The pose files of a running estimate are rewritten about this often (s; more rarely when writing them takes
#: long), so that the folder of a run that is killed holds the poses of what it finished.
CHECKPOINT_SECONDS = 20.0
#: Groups of hypotheses.h5 that hold a texture model: the current one and the slot the next is written into.
TEXTURE_SLOTS = ("texture", "texture_next", "texture_swap")

__all__ = [
    "ALL_STAGES",
    "MODES",
    "SINGLE_FRAME_MODE",
    "TEMPORAL_STAGES",
    "EstimateReport",
    "UncheckedResumeWarning",
    "UntrainedLibraryWarning",
    "best_of_top_k_errors",
    "estimate_sequence",
    "transition_model_for",
]


class UntrainedLibraryWarning(UserWarning):
    """The library holds no trained models; generic stand-ins are used."""


@dataclass
class EstimateReport:
    out_dir: Path
    n_frames: int
    n_found: int
    seconds_per_frame: float
    stage_seconds: dict[str, float] = field(default_factory=dict)
    resumed_frames: int = 0
    mode: str = "full"
    #: Mean wall time per computed frame (decoding and writing included; the first left out when there are
    #: more).  With -j > 1 the next frame is prepared ahead (frames_ahead), so the stage times overlap.
    wall_seconds_per_frame: float = 0.0
    #: Frames whose pre-processing found the footage implausible (run.json's ``preprocess_health``).
    flagged_frames: tuple[int, ...] = ()
    #: The body the run estimated with when not the generic one (run.json's ``body``): a given body file or
    #: the adapted body (mvpose.estimate.body_adaptation) with its fit's figures; None: the generic body.
    body: dict | None = None


def _flagged_frames(h5, frames: list[int]) -> dict:
    """The frames whose pre-processing health record (``preprocess_health``) says the footage looked implausible,
    with the reasons: ``{"n_flagged", "flagged_frames", "reasons": {frame: [...]}}`` for run.json."""
    reasons: dict[str, list] = {}
    group = h5.get("frames") if h5 is not None and h5.id.valid else None
    for f in frames:
        g = group.get(f"{int(f):06d}") if group is not None else None
        text = g.attrs.get("preprocess_health") if g is not None else None
        if not text:
            continue
        record = json.loads(text)
        if not record.get("ok", True):
            reasons[str(int(f))] = list(record.get("reasons", []))
    return {"n_flagged": len(reasons), "flagged_frames": [int(f) for f in reasons], "reasons": reasons}


def _fill_frame(g, r: FrameResult, online: int | None, trajectories, detections, attrs: dict) -> None:
    """Write frame ``r`` into the (new) group ``g``; ``attrs`` are further attributes (wall time, texture state)."""
    g["pose"] = np.asarray(r.pose, np.float64).reshape(-1, 13)
    g["root"] = np.asarray(r.root, np.float64).reshape(-1, 3)
    g["score"] = np.asarray(r.score, np.float64)
    g["source"] = np.asarray(r.source, np.int8)
    g["optimised"] = np.asarray(r.optimised, bool)
    for stage, (pose, root) in r.stages.items():
        sg = g.create_group(f"stage_{stage}")
        sg["pose"] = np.asarray(pose, np.float64).reshape(-1, 13)
        sg["root"] = np.asarray(root, np.float64).reshape(-1, 3)
    if detections is not None:
        dg = g.create_group("detections")
        dg["pose"] = np.asarray(detections[0], np.float64).reshape(-1, 13)
        dg["root"] = np.asarray(detections[1], np.float64).reshape(-1, 3)
    if trajectories is not None:
        tg = g.create_group("trajectories")
        tg.create_dataset("nodes", data=trajectories.nodes.astype(np.int32), compression="gzip", shuffle=True)
        tg["scores"] = trajectories.scores
        tg["frames"] = trajectories.frames
    g.attrs["found"] = bool(r.found)
    g.attrs["online_node"] = -1 if online is None else int(online)
    g.attrs["counts"] = json.dumps(r.counts)
    g.attrs["timings"] = json.dumps(r.timings)
    for k, v in attrs.items():
        g.attrs[k] = v


def _read_frame(frame: int, g) -> FrameResult | None:
    """The stored frame ``frame`` (None when its group lacks something, e.g. written by an older mvpose)."""
    try:
        stages = {k[len("stage_") :]: (g[k]["pose"][()], g[k]["root"][()]) for k in g if k.startswith("stage_")}
        return FrameResult(
            frame,
            bool(g.attrs["found"]),
            g["pose"][()],
            g["root"][()],
            g["score"][()],
            json.loads(g.attrs["counts"]),
            json.loads(g.attrs["timings"]),
            stages,
            g["source"][()] if "source" in g else None,
            g["optimised"][()] if "optimised" in g else None,
        )
    except KeyError:
        return None


def _write_arrays(h5, name: str, arrays: dict, frame: int) -> None:
    """``arrays`` into the group ``name`` (attribute ``frame``); an array whose shape and type are unchanged is
    overwritten in place, which costs a third of deleting and re-creating it (a texture model's arrays keep their
    shapes over a run)."""
    g = h5.require_group(name)
    for k in [k for k in g if k not in arrays]:
        del g[k]
    for k, v in arrays.items():
        v = np.asarray(v)
        old = g.get(k)
        if old is not None and old.shape == v.shape and old.dtype == v.dtype:
            old[()] = v
            continue
        if old is not None:
            del g[k]
        g[k] = v
    g.attrs["frame"] = int(frame)


def _promote_texture(h5) -> None:
    """After the frame that made it is written: the model in ``texture_next`` becomes ``texture`` (the one it
    replaces becomes the next slot to write into)."""
    if "texture_next" not in h5:
        return
    if "texture" in h5:
        h5.move("texture", "texture_swap")
        h5.move("texture_next", "texture")
        h5.move("texture_swap", "texture_next")
    else:
        h5.move("texture_next", "texture")
    h5.flush()


def _stored_texture(h5, frame: int | None) -> dict | None:
    """The stored texture model's arrays as they were after ``frame`` (None: the latest, for a file written
    before the slots), and the slots tidied so that ``texture`` holds it; None when there is none."""
    slots = [s for s in TEXTURE_SLOTS if s in h5]
    if frame is None:
        chosen = "texture" if "texture" in h5 else None
    else:
        chosen = next((s for s in slots if int(h5[s].attrs.get("frame", -2)) == int(frame)), None)
    if chosen is None:
        return None
    arrays = {k: v[()] for k, v in h5[chosen].items()}
    for s in slots:
        if s != chosen:
            del h5[s]
    if chosen != "texture":
        h5.move(chosen, "texture")
    return arrays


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


def _pose_table(results: list[FrameResult], choice: dict[int, int], frame_rate: float, pipeline: SingleFramePipeline):
    """The poses table of the chosen node of each frame (``choice``: frame -> node); other frames empty."""
    from mvpose.sequence.pose_table import PoseTable

    n = len(results)
    pose = np.full((n, 13), np.nan)
    root = np.full((n, 3), np.nan)
    ll = np.full(n, np.nan)
    rank = np.full(n, -1)
    source = np.array([""] * n, dtype=object)
    for i, r in enumerate(results):
        j = choice.get(r.frame)
        if j is None or j < 0 or j >= len(r.score):
            continue
        pose[i], root[i], ll[i] = r.pose[j], r.root[j], r.score[j]
        rank[i] = 0
        source[i] = "prediction" if int(r.source[j]) == 1 else "detection"
    kp = np.full((n, 8, 3), np.nan)
    ok = rank >= 0
    if ok.any():
        kp[ok] = pipeline.keypoints(pose[ok], root[ok])
    frames = np.array([r.frame for r in results], dtype=np.int64)
    return PoseTable(
        frame=frames,
        time=frames / frame_rate,
        person=np.where(ok, 0, -1),
        pose=pose,
        root=root,
        keypoints=kp,
        log_likelihood=ll,
        rank=rank,
        source=source.astype(str),
    )


def transition_model_for(library, frame_rate: float):
    """The transition model of eq. 17 at ``frame_rate``: the trained one of the opened ``library``
    (:class:`~mvpose.library.library_file.LibraryFile`, read without opening the file again), else (with a
    warning) one fitted to the package's procedural motion (mvpose.motion.procedural), which is generic but
    better than nothing."""
    from mvpose.models.transition_model import TransitionModel

    if library.has("models"):
        from mvpose.models.trained_models import load_models

        model = load_models(library).transition
    else:
        from mvpose.motion.procedural import generate_motion

        warnings.warn(
            f"{library.path} has no trained models; temporal integration uses a transition model fitted to "
            "procedural motion. Run `mvpose train` on the library for the learned one.",
            UntrainedLibraryWarning,
            stacklevel=2,
        )
        clips = [generate_motion(seed, 60.0, frame_rate) for seed in range(4)]
        model = TransitionModel.fit(clips, frame_rate)
    if abs(model.frame_rate - frame_rate) > 1e-6 * frame_rate:
        model = model.at_frame_rate(frame_rate)
    return model


class _Temporal:
    """The per-sequence state of §3.7–3.8 wired for :func:`estimate_sequence`."""

    def __init__(self, pipeline: SingleFramePipeline, config: EstimateConfig, transition, frame_rate: float):
        from mvpose.temporal.kalman_prediction import ConstantAccelerationModel
        from mvpose.temporal.trajectory_tracker import TrajectoryTracker

        tc = config.temporal
        self.pipeline = pipeline
        self.config = config
        self.mode = config.mode
        self.tracker = TrajectoryTracker(transition, window=tc.window_frames, k_traj=tc.k_traj)
        self.kalman = ConstantAccelerationModel(
            dt=1.0 / frame_rate,
            jerk_sigma=tc.kalman_jerk_sigma,
            measurement_sigma=tc.kalman_measurement_sigma_cm / 100.0,
        )
        self.n_predictions = round(tc.prediction_fraction * config.cascade.k_pos_ver_rdr)
        self.texture = None
        if self.mode == "full":
            from mvpose.texture.texture_model import TextureModel

            xc = config.texture
            resolutions = {
                "torso": xc.r_torso_px,
                "neck": xc.r_neck_px,
                "head": xc.r_head_px,
                "upper_arm": xc.r_upper_arm_px,
                "lower_arm": xc.r_lower_arm_px,
                "hand": xc.r_hand_px,
            }
            self.texture = TextureModel.from_model(
                pipeline.model,
                resolutions=resolutions,
                alpha=xc.alpha,
                initial_variance=xc.initial_variance,
                weight=xc.weight,
                likelihood_parts=xc.likelihood_parts,
            )
        self.frames_tracked = 0
        self.acquisitions = 0
        #: The last frame pushed (its best hypotheses are carried into the next frame's predictions).
        self.last_result: FrameResult | None = None
        #: (frame, mean maps) after the 1st, 6th, 36th, 236th acquisition (Fig. 8 shows frames 15, 20, 50, 250).
        self.snapshots: list[tuple[int, dict]] = []

    def restore_texture(self, arrays: dict | None, acquisitions: int, snapshots: list[tuple[int, dict]]) -> None:
        """The texture model as it was (``arrays`` of :meth:`TextureModel.to_arrays`; None: none learned yet),
        with its acquisition count and the snapshots of Fig. 8 made so far."""
        if self.texture is None:
            return
        if arrays is not None:
            from mvpose.texture.texture_model import TextureModel

            self.texture = TextureModel.from_arrays(self.pipeline.model, arrays)
        self.acquisitions = int(acquisitions)
        self.snapshots = list(snapshots)

    def predictions(self, frame: int):
        """The next frame's predictions (§3.7) and, with ``[temporal] carry_forward``, the last frame's best
        hypotheses as they are; None: none."""
        if self.mode == "shape-detections" or self.tracker.length == 0:
            return None
        poses, roots = [], []
        if self.n_predictions > 0:
            rng = np.random.default_rng([self.config.temporal.seed, int(frame)])
            pred = self.tracker.predict(self.pipeline.model, self.n_predictions, rng, self.kalman)
            if pred is not None:
                poses.append(pred.pose)
                roots.append(pred.root)
        n_carry = self.config.temporal.carry_forward
        last = self.last_result
        if n_carry > 0 and last is not None and last.found and len(last.score):
            poses.append(last.pose[:n_carry])
            roots.append(last.root[:n_carry])
        return (np.concatenate(poses), np.concatenate(roots)) if poses else None

    def texture_hook(self):
        if self.texture is None or not self.texture.has_model:
            return None
        return self.texture.log_likelihood

    def push(self, r: FrameResult):
        from mvpose.temporal.trajectory_tracker import TrellisFrame

        self.last_result = r
        if not r.found or len(r.score) == 0:
            self.tracker.push(None, frame=r.frame)
            return None, None
        nodes = TrellisFrame(
            r.frame,
            r.pose,
            r.root,
            self.config.temporal.observation_weight * np.asarray(r.score, np.float64),
            self.pipeline.keypoints(r.pose, r.root),
            np.asarray(r.source, np.int8),
            np.asarray(r.optimised, bool),
        )
        traj = self.tracker.push(nodes)
        self.frames_tracked += 1
        return traj, self.tracker.online_best()

    def update_texture(self, r: FrameResult, node: int | None) -> bool:
        """§3.8: acquire from the best trajectory's pose at this frame (optimised first if it was not)."""
        if self.texture is None or node is None or self.frames_tracked < self.config.texture.start_frame:
            return False
        pose, root = r.pose[node], r.root[node]
        if not bool(r.optimised[node]):
            pose, root = self.pipeline.optimise(pose[None], root[None])
            pose, root = pose[0], root[0]
        feats = self.pipeline.last_features
        if not feats:
            return False
        self.texture.update(self.pipeline.last_full_images, self.pipeline.last_full_cameras, pose, root)
        self.acquisitions += 1
        if self.acquisitions in (1, 6, 36, 236):
            self.snapshots.append((r.frame, self.texture.mean_maps()))
        return True


def _open_detections(path, pipeline: SingleFramePipeline, own: Path):
    """The hypotheses.h5 of ``path`` (a results folder or the file) opened for reading, after checking that its
    detections were made with this library and these detection settings; None for None."""
    if path is None:
        return None
    import h5py

    p = Path(path)
    p = p / "hypotheses.h5" if p.is_dir() else p
    if not p.is_file():
        raise MvposeError(f"--detections-from {path}: no hypotheses.h5 there (run mvpose estimate into it first)")
    if p.resolve() == own.resolve():
        raise MvposeError(f"--detections-from {path} is the output of this run; give an earlier run's folder")
    h5 = h5py.File(p, "r")
    theirs = h5.attrs.get("detection_signature")
    if theirs != pipeline.detection_signature():
        h5.close()
        raise MvposeError(
            f"--detections-from {path}: its detections were made with another library or other detection settings "
            "(preprocess, matching, k_pos_sel, k_pos_ver_ex, ...); rerun without --detections-from, or use the "
            "same library and configuration up to exemplar verification"
        )
    return h5


def _stored_detections(h5, frame: int, where):
    if h5 is None:
        return None
    g = h5.get(f"frames/{frame:06d}")
    if g is None:
        raise MvposeError(f"--detections-from {where}: frame {frame} is not in it; it must cover the frames run here")
    if "detections" not in g:
        return np.zeros((0, 13)), np.zeros((0, 3))
    return g["detections/pose"][()], g["detections/root"][()]


def _write_texture_figures(folder: ResultsFolder, temporal: _Temporal, ordered: list[FrameResult], best_path: dict):
    from mvpose.texture.texture_figures import write_progression_figure, write_textured_body_figure

    last = max(best_path)
    r = next(r for r in ordered if r.frame == last)
    j = best_path[last]
    with folder.atomic("texture_views.png") as tmp:
        write_textured_body_figure(tmp, temporal.texture, r.pose[j], r.root[j])
    snaps = list(temporal.snapshots)
    if not snaps or snaps[-1][0] != last:
        snaps.append((last, temporal.texture.mean_maps()))
    with folder.atomic("texture_progression.png") as tmp:
        write_progression_figure(tmp, snaps)


class _CascadeRun:
    """One run of the cascade over the frames of a sequence into a results folder.

    The finished frames at the start of the range are replayed (:meth:`replay`), every frame from the first
    other one on is computed (:meth:`step`), and :meth:`finish` writes the pose files and run.json (also of
    an unfinished run: at checkpoints, on an interrupt or after a failed write).  The finished frames are
    decoded and pre-processed again before the first computed frame, so the pre-processor is where it was.
    With threads to spare each frame is pre-processed two frames ahead on one thread and detected one frame
    ahead on another, while the frame before it finishes; where numba's threading layer cannot take two
    threads' parallel kernels only the pre-processing runs ahead (one frame) and the detections run here.
    """

    def __init__(
        self,
        seq,
        pipeline: SingleFramePipeline,
        config: EstimateConfig,
        transition,
        folder: ResultsFolder,
        *,
        library,
        source_h5=None,
        detections_from=None,
        progress=None,
        texture_figures: bool = False,
        checkpoint_seconds: float | None = CHECKPOINT_SECONDS,
        n_jobs: int = 1,
        start: float | None = None,
        body: dict | None = None,
        facing_reference: dict[int, np.ndarray] | None = None,
        facing_penalty: float = 0.0,
    ):
        self.seq = seq
        self.body = body
        # frame -> pose (13,) whose facing the frame's hypotheses keep (the body adaptation's first pass).
        self.facing_reference = facing_reference or {}
        self.facing_penalty = float(facing_penalty)
        self.pipeline = pipeline
        self.config = config
        self.transition = transition
        self.folder = folder
        self.library = library
        self.source_h5 = source_h5
        self.detections_from = detections_from
        self.progress = progress
        self.texture_figures = texture_figures
        self.checkpoint_seconds = checkpoint_seconds
        self.n_jobs = int(n_jobs)
        self.start = time.perf_counter() if start is None else start
        self.single_frame = config.mode == SINGLE_FRAME_MODE
        self.temporal = _Temporal(pipeline, config, transition, seq.frame_rate)
        self.todo = list(seq.frames)
        # The finished frames that are replayed: the longest readable prefix of the range.
        stored = folder.finished_frames()
        self.stored = stored
        self.done: dict[int, FrameResult] = {}
        for f in self.todo:
            r = _read_frame(f, stored[f]) if f in stored else None
            if r is None:
                break
            self.done[f] = r
        self.results: dict[int, FrameResult] = {}
        self.online: dict[int, int] = {}
        self.walls: list[float] = []
        self.texture_frame = -1
        self._t_last = time.perf_counter()

    # -- the four steps -----------------------------------------------------
    def replay(self, f: int) -> None:
        """A finished frame: its stored hypotheses into the trellis (no images needed)."""
        r = self.done[f]
        self.results[f] = r
        if not self.single_frame:
            self.temporal.push(r)
            node = self.temporal.tracker.online_best()
            if node is not None:
                self.online[f] = node

    def resume_texture(self) -> None:
        """Before the first computed frame: the texture model, its acquisition count and Fig. 8's snapshots as
        they were after the last replayed frame."""
        if self.temporal.texture is None or not self.done:
            return
        h5 = self.folder.h5
        g = self.stored[max(self.done)]
        tf = g.attrs.get("texture_frame")
        frame = None if tf is None else int(tf)  # None: written before the texture slots (the latest model)
        with self.folder.writing():
            arrays = _stored_texture(h5, frame) if frame is None or frame >= 0 else None
            if frame is not None and frame < 0:  # no model learned yet: models of later frames are stale
                for s in [s for s in TEXTURE_SLOTS if s in h5]:
                    del h5[s]
        if frame is not None and frame >= 0 and arrays is None:
            raise MvposeError(
                f"{self.folder.path / 'hypotheses.h5'} lacks the texture model after frame {frame}, so the run "
                "cannot continue exactly; choose another --out"
            )
        acquisitions = int(g.attrs.get("texture_acquisitions", 0))
        if tf is None and arrays is not None:
            acquisitions = int(np.asarray(arrays.get("n_acquisitions", 0)))
        snapshots = []
        for name, sg in sorted(h5.get("texture_snapshots", {}).items(), key=lambda kv: int(kv[0])):
            if int(name) <= acquisitions:
                snapshots.append((int(sg.attrs["frame"]), {k: v[()] for k, v in sg.items()}))
        self.temporal.restore_texture(arrays, acquisitions, snapshots)
        self.texture_frame = -1 if frame is None else frame

    def step(self, f: int, images, pre) -> FrameResult:
        """A computed frame: the cascade, temporal integration and the texture update; written when complete."""
        pipeline, temporal, folder = self.pipeline, self.temporal, self.folder
        folder.check_space(f)
        node = traj = None
        acquired = False
        if self.single_frame:
            r = pipeline.process(f, images, prepared=pre)
        else:
            t = time.perf_counter()
            preds = temporal.predictions(f)
            t_pred = time.perf_counter() - t
            r = pipeline.process(f, images, predictions=preds, texture=temporal.texture_hook(), prepared=pre)
            reference = self.facing_reference.get(f)
            if reference is not None and self.facing_penalty > 0 and r.found and len(r.score):
                r = _keep_facing(r, reference, self.facing_penalty)
            t = time.perf_counter()
            traj, node = temporal.push(r)
            r.timings["temporal_integration"] = time.perf_counter() - t
            r.timings["prediction"] = t_pred
            t = time.perf_counter()
            n_snapshots = len(temporal.snapshots)
            acquired = temporal.update_texture(r, node)
            if acquired:
                # Into the spare slot: the model the last finished frame needs stays whole until this frame is.
                self.texture_frame = f
                with folder.writing():
                    _write_arrays(folder.h5, "texture_next", temporal.texture.to_arrays(), f)
                    if len(temporal.snapshots) > n_snapshots:
                        snap = folder.h5.require_group("texture_snapshots")
                        name = str(temporal.acquisitions)
                        if name in snap:
                            del snap[name]
                        _write_arrays(snap, name, temporal.snapshots[-1][1], f)
            r.timings["texture"] = time.perf_counter() - t
        wall = time.perf_counter() - self._t_last
        attrs = {"wall_seconds": wall}
        health = getattr(getattr(pre, "features", None), "health", None)
        if health is not None:
            # Whether the footage looked plausible to the pre-processing (mvpose.preprocess.frame_health).
            attrs["preprocess_health"] = json.dumps(health.to_record(), sort_keys=True)
        if not self.single_frame:
            attrs.update(texture_frame=int(self.texture_frame), texture_acquisitions=int(temporal.acquisitions))
        detections = pipeline.last_detections
        folder.write_frame(f, lambda g: _fill_frame(g, r, node, traj, detections, attrs))
        if acquired:
            with folder.writing():
                _promote_texture(folder.h5)
        self.results[f] = r
        if node is not None:
            self.online[f] = node
        self.walls.append(wall)
        return r

    def finish(self, complete: bool = True) -> EstimateReport:
        """The pose files and run.json of the frames finished so far (all of them when ``complete``)."""
        seq, pipeline, folder, config = self.seq, self.pipeline, self.folder, self.config
        single_frame = self.single_frame
        ordered = [self.results[f] for f in self.todo if f in self.results]
        single = {r.frame: 0 for r in ordered if r.best is not None}
        # Without temporal integration the answer is the best single-frame pose of each frame.
        best_path = single if single_frame else self.temporal.tracker.best_whole_path()
        if ordered:
            single_table = _pose_table(ordered, single, seq.frame_rate, pipeline)
            table = single_table if single_frame else _pose_table(ordered, best_path, seq.frame_rate, pipeline)
            folder.write_pose_files("poses", table, seq.frame_rate, pipeline.model)
            if not single_frame:
                online_table = _pose_table(ordered, self.online, seq.frame_rate, pipeline)
                folder.write_pose_files("poses_online", online_table, seq.frame_rate, pipeline.model, ("csv", "trc"))
            folder.write_pose_files("poses_single_frame", single_table, seq.frame_rate, pipeline.model, ("csv",))
        texture = self.temporal.texture
        if complete and self.texture_figures and texture is not None and texture.has_model and best_path:
            _write_texture_figures(folder, self.temporal, ordered, best_path)
        computed = [r for r in ordered if r.frame not in self.done]
        stages = STAGES if single_frame else ALL_STAGES
        stage_seconds = {
            s: float(np.mean([r.timings.get(s, 0.0) for r in computed])) if computed else 0.0 for s in stages
        }
        n_found = int(sum(1 for r in ordered if r.best is not None))
        sources = [int(r.source[j]) for r in ordered if (j := best_path.get(r.frame)) is not None]
        walls = self.walls
        run = {
            "mvpose_version": __version__,
            "python": platform.python_version(),
            "complete": bool(complete),
            "sequence": str(Path(seq.path).resolve()),
            "library": str(Path(self.library).resolve()),
            "library_identity": pipeline.library.attrs.get("identity_fingerprint"),
            "library_content_sha256": pipeline.library.attrs.get("content_sha256"),
            # Pose selection's leaf DTs: memory-mapped from the library, or rendered as the frames meet them.
            "library_leaf_dts": "stored" if pipeline.leaf_dts.stored is not None else "rendered on demand",
            "config": config.to_dict(),
            "mode": config.mode,
            "mode_description": MODES.get(config.mode, config.mode),
            "transition_model": {
                "frame_rate": self.transition.frame_rate,
                "sources": list(self.transition.sources)[:20],
            },
            "frames": {
                "first": self.todo[0] if self.todo else None,
                "count": len(ordered),
                "requested": len(self.todo),
                "found": n_found,
                "resumed": len(self.done),
                "computed": len(computed),
                "best_trajectory": len(best_path),
                "best_trajectory_predictions": int(sum(sources)),
            },
            "seconds_per_frame_mean_by_stage": stage_seconds,
            "seconds_per_frame": float(sum(stage_seconds.values())),
            # Decoding included, the first computed frame (cold caches) left out when there are more.
            "wall_seconds_per_frame": float(np.mean(walls[1:] if len(walls) > 1 else walls)) if walls else 0.0,
            "wall_seconds": time.perf_counter() - self.start,
            "counts_mean_by_stage": {
                s: float(np.mean([r.counts.get(s, 0) for r in computed])) if computed else 0.0
                for s in (*STAGES, "predictions")
            },
        }
        run["preprocess_health"] = _flagged_frames(folder.h5, [r.frame for r in ordered])
        # Plain or robust pre-processing, and what the probe of the first frames found (preprocess_choice).
        run["preprocess_choice"] = pipeline.preprocess_choice.to_record()
        if self.body is not None:
            run["body"] = self.body
        folder.write_run_json(run)
        return EstimateReport(
            folder.path, len(ordered), n_found, run["seconds_per_frame"], stage_seconds, len(self.done),
            config.mode, run["wall_seconds_per_frame"], tuple(run["preprocess_health"]["flagged_frames"]),
            self.body,
        )  # fmt: skip

    # -- the loop -----------------------------------------------------------
    def _stream(self, computed: list[int]) -> None:
        pipeline = self.pipeline
        wanted = set(computed)

        def prepare(f: int, images):
            stored = _stored_detections(self.source_h5, f, self.detections_from) if f in wanted else None
            return pipeline.prepare(f, images, stored, detect=False)

        def detect(f: int, pre):
            return pipeline.detect(pre) if f in wanted else pre

        detect_ahead = self.n_jobs > 1 and parallel_kernels_threadsafe()
        # Every frame is pre-processed, the replayed ones too (the pre-processor's state carries over).
        ahead = FramesAhead(
            self.seq.iter_frames(),
            prepare,
            lambda f: True,
            then=detect if detect_ahead else None,
            ahead=self.n_jobs > 1,
        )
        self.resume_texture()
        with ahead:
            self._t_last = time.perf_counter()
            for i, (f, images, pre) in enumerate(ahead):
                r = None
                if f in wanted:
                    r = self.step(f, images, pre)
                    # The pose files of what is finished, now and then: a killed run's folder is readable.
                    self.folder.checkpoint(lambda: self.finish(complete=False), self.checkpoint_seconds)
                else:
                    self.replay(f)
                if self.progress is not None:
                    self.progress(i + 1, len(self.todo), r)
                self._t_last = time.perf_counter()

    def run(self) -> EstimateReport:
        computed = self.todo[len(self.done) :]
        try:
            if computed:
                self._stream(computed)
            else:  # every frame is finished: replay them all (no frame to decode)
                for i, f in enumerate(self.todo):
                    self.replay(f)
                    if self.progress is not None:
                        self.progress(i + 1, len(self.todo), None)
        except BaseException as exc:
            self.folder.keep_unfinished(exc, len(self.results), len(self.todo), lambda: self.finish(complete=False))
            raise
        return self.finish(complete=True)


#: hypotheses.h5 attribute with the JSON figures of the body adaptation (run.json's ``body``), kept for a resume.
BODY_ATTR = "body_adaptation"


def _given_body(path, config: EstimateConfig, settings: dict):
    """The body of ``--body path`` (None for None), its fingerprint put into the run's ``settings``; with adaptation
    off, the ``body_adaptation`` section is left out of ``settings`` so that folders of runs made before it
    existed stay resumable."""
    from mvpose.body.body_model import load_body_model

    if not config.body_adaptation.enabled:
        settings["config"].pop("body_adaptation", None)
    if path is None:
        return None
    model = load_body_model(path)
    settings["body"] = model.fingerprint()
    return model


def _use_given_body(pipeline: SingleFramePipeline, folder: ResultsFolder, model, path) -> dict:
    """Estimate with the given body; a copy of it goes into the results folder."""
    from mvpose.estimate.body_adaptation import body_dimensions, write_body_toml

    write_body_toml(folder.path / BODY_TOML, model, f"The body this run estimated with, from {Path(path).name}.")
    pipeline.use_body(model)
    return {"source": "given", "file": str(Path(path).resolve()), "name": model.name,
            "fingerprint": model.fingerprint(), "dimensions": body_dimensions(model)}  # fmt: skip


def _keep_facing(r: FrameResult, reference, penalty: float) -> FrameResult:
    """``r`` with the hypotheses facing away from ``reference`` (13,) penalised by ``penalty`` and re-ranked."""
    from mvpose.estimate.facing_twins import penalise_other_facing

    score, order = penalise_other_facing(reference, r.pose, r.score, penalty)
    return replace(r, pose=r.pose[order], root=r.root[order], score=score[order], source=r.source[order],
                   optimised=r.optimised[order])  # fmt: skip


#: Subfolder of the results folder with the tracked first pass of the body adaptation (``first_pass = "tracked"``).
FIRST_PASS_DIR = "body_first_pass"


#: The groups of hypotheses.h5 that hold a run's finished frames and its texture model.
_RUN_GROUPS = ("frames", "texture", "texture_next", "texture_snapshots")


def _reuse_first_pass(folder: ResultsFolder, pipeline: SingleFramePipeline, sub: Path) -> int:
    """Start the main pass from the tracked first pass's frames when the body stayed the generic one.

    The first pass is this run with the library's body over the first frames, so with the generic body kept its
    frames are the main pass's, bit for bit, and the main pass resumes from them (a resumed run is the same as
    one never stopped; ``tests/estimate/test_run_estimate_resume.py``).  Returns how many frames it took."""
    import h5py

    generic = pipeline.model.fingerprint() == pipeline.library_model.fingerprint()
    if not generic or folder.finished_frames() or not ResultsFolder.has_finished_frames(sub):
        return 0
    with h5py.File(sub / HYPOTHESES, "r") as src, folder.writing():
        for name in _RUN_GROUPS:
            if name in src:
                if name in folder.h5:
                    del folder.h5[name]
                src.copy(src[name], folder.h5, name=name)
        n = len(src["frames"])
    return n


def _facing_reference(out: Path, config: EstimateConfig, body: dict | None) -> tuple[dict | None, float]:
    """The first pass's pose per frame (frame -> (13,) rad) and the penalty with which the main pass keeps its
    facing (``[body_adaptation] facing_penalty``), when a tracked first pass adapted the body; else (None, 0)."""
    from mvpose.sequence.pose_table import read_pose_table

    ba = config.body_adaptation
    table_path = out / FIRST_PASS_DIR / "poses.csv"
    adapted = body is not None and body.get("source") == "adapted" and (body.get("significance") or {}).get("kept")
    if not (ba.enabled and ba.first_pass == "tracked" and ba.facing_penalty > 0 and adapted and table_path.is_file()):
        return None, 0.0
    table = read_pose_table(table_path)
    poses = {int(f): np.asarray(p, dtype=np.float64) for f, p in zip(table.frame, table.pose, strict=True)}
    return {f: p for f, p in poses.items() if np.isfinite(p).all()}, float(ba.facing_penalty)


def _adapted_body(
    pipeline: SingleFramePipeline,
    folder: ResultsFolder,
    seq,
    config,
    n_jobs,
    progress,
    fit_progress=None,
    run_first_pass: Callable[[int], Path] | None = None,
) -> dict:
    """``[body_adaptation]``: the body fitted to the subject (mvpose.estimate.body_adaptation), in use from now on.

    A folder that holds it already (a resumed run) reuses it; else a first pass with the library's body over the
    calibration frames (:meth:`SingleFramePipeline.fresh_pass`: the same opened library, a pre-processor of its own,
    so the main pass pre-processes from the first frame as usual)
    gives the hypotheses the fit starts from.  The body goes to ``body.toml``, its figures to hypotheses.h5 (for
    a resume) and to run.json.
    """
    from mvpose.body.body_model import load_body_model
    from mvpose.estimate.body_adaptation import (
        calibration_frame_indices,
        collect_calibration_frames,
        fit_body,
        raised_arm_frames,
        tracked_calibration_frames,
        write_body_toml,
    )
    from mvpose.sequence.pose_table import read_pose_table

    ba = config.body_adaptation
    path = folder.path / BODY_TOML
    if path.is_file():
        model = load_body_model(path)
        record = json.loads(folder.h5.attrs.get(BODY_ATTR, "{}"))
        if record.get("fingerprint") != model.fingerprint():
            raise MvposeError(
                f"{path} is not the body this run fitted (it was changed or replaced); restore it, or choose "
                "another --out"
            )
        pipeline.use_body(model)
        return record
    if folder.finished_frames():
        raise MvposeError(
            f"{folder.path} holds finished frames but no {BODY_TOML}, so the body they were estimated with is "
            "unknown; choose another --out"
        )
    indices = calibration_frame_indices(seq.frames, ba.frames, ba.stride)
    table = None
    if ba.first_pass == "tracked":
        if run_first_pass is None:  # pragma: no cover - estimate_sequence always passes it
            raise ValueError("first_pass = 'tracked' needs run_first_pass")
        table = read_pose_table(run_first_pass(indices[-1] + 1))
        gap = max(1, math.ceil(ba.min_gap_s * seq.frame_rate - 1e-9))
        indices = raised_arm_frames(table, ba.frames, ba.raised_wrist_m, ba.raised_wrists, gap)
    if len(indices) < ba.min_frames:
        # Too little to tell the subject's arms from the generic body's: estimate with the generic body.
        record = {"source": "generic", "calibration_frames": [int(f) for f in indices],
                  "reason": f"{len(indices)} frame(s) of the first pass with "
                  f"{'both wrists' if ba.raised_wrists == 2 else 'a wrist'} raised at least "
                  f"{ba.raised_wrist_m:g} m above the torso centre, {ba.min_gap_s:g} s apart; the fit needs "
                  f"{ba.min_frames}",
                  "fingerprint": pipeline.library_model.fingerprint()}  # fmt: skip
        write_body_toml(path, pipeline.library_model, "The generic body: " + record["reason"] + ".")
        with folder.writing():
            folder.h5.attrs[BODY_ATTR] = json.dumps(record, sort_keys=True)
        return record
    calibration = pipeline.fresh_pass(seq)
    prior = pipeline.start_xy
    calibration.preprocessor.prior_xy = None if prior is None else np.array(prior, dtype=np.float64)
    if table is not None:
        frames = tracked_calibration_frames(calibration, seq, indices, table, progress)
    else:
        frames = collect_calibration_frames(calibration, seq, indices, ba.hypotheses, progress)
    fit = fit_body(
        pipeline.library_model, frames, config.cascade, library_scale=pipeline.library_scale, settings=ba,
        n_threads=n_jobs, progress=fit_progress,
    )  # fmt: skip
    del calibration
    record = {"source": "adapted", **fit.to_record(), "fingerprint": fit.model.fingerprint()}
    lines = [f"{k} = {v:.4f}" for k, v in record["scales"].items()]
    write_body_toml(
        path, fit.model,
        "The generic body adapted to this run's subject by mvpose.estimate.body_adaptation (docs/body_adaptation.md):\n"
        + ", ".join(lines) + f"; eq. 9 chamfer of the calibration frames {fit.chamfer_start_px:.3f} px -> "
        f"{fit.chamfer_end_px:.3f} px.",
    )  # fmt: skip
    with folder.writing():
        folder.h5.attrs[BODY_ATTR] = json.dumps(record, sort_keys=True)
    pipeline.use_body(fit.model)
    return record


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
    texture_figures: bool = False,
    detections_from: str | Path | None = None,
    start_xy: tuple[float, float] | None = None,
    keypoints2d: str | Path | None = None,
    checkpoint_seconds: float | None = CHECKPOINT_SECONDS,
    body: str | Path | None = None,
    body_progress: Callable[[str, int, int], None] | None = None,
    _shared_pipeline: SingleFramePipeline | None = None,
) -> EstimateReport:
    """Run the whole system (``config.mode``, Table 1) over ``frames`` of ``seq_dir``; write the results folder.

    ``resume``: continue the run in ``out_dir`` (the same result, bit for bit, as a run never stopped; refused
    when the folder was started with other settings, on another sequence or at another first frame).
    ``texture_figures`` (mode ``full``): also write ``texture_views.png`` (the learned texture model on the
    last pose of the best trajectory, from several viewpoints, Fig. 7) and ``texture_progression.png`` (its
    mean maps after 1, 6, 36 and 236 acquisitions and at the end, Fig. 8).
    ``detections_from``: a results folder (or its hypotheses.h5) of an earlier run on the same sequence with
    the same library and detection settings; its stored detections (after §3.6.1) are reused, so only
    rendering verification onwards runs (how the configurations of Table 1 share one detection pass).
    ``start_xy``: (x, y) m, world floor position of the subject at the first frame; in a scene with several
    people it picks which one to follow (default: the blob nearest to no prior, i.e. the first found).
    ``keypoints2d``: a folder of per-camera 2D detections (OpenPose JSON layout) used as an extra cue
    (:mod:`mvpose.estimate.keypoint_cue`, settings in ``config.keypoints``); None: the paper's system.
    ``checkpoint_seconds``: how often the pose files are rewritten while the run goes on (None: only at the end).
    ``body``: a body TOML (:func:`~mvpose.body.body_model.load_body_model`) to estimate with instead of the
    generic body (rendering verification, local optimisation, texture, output keypoints; the library keeps its
    own body for the detections; ``[body_adaptation]`` is then off).  Else ``config.body_adaptation.enabled`` fits
    the body to the subject first (:func:`_adapted_body`, docs/body_adaptation.md; where the generic body stays,
    the main pass starts from the first pass's frames); ``body_progress(step, i, n)`` reports it: ``step``
    ``"first pass"`` (the frames of a tracked first pass), ``"calibration frames"`` (the frames pre-processed for
    the fit), ``"fit"`` (evaluations of the fit's objective, of at most ``n``).
    Either way the body is written to ``out_dir/body.toml`` and described in run.json (``body``).
    ``_shared_pipeline`` (internal, the adaptation's first pass): a pipeline of the same library and settings whose
    opened library, tree and caches this run uses (:meth:`SingleFramePipeline.fresh_pass`) instead of opening them.
    An interrupt (KeyboardInterrupt) writes the pose files of the finished frames and raises
    :class:`~mvpose.export.errors.RunInterrupted`; a failed write raises :class:`~mvpose.errors.OutputWriteError`.
    """
    from mvpose.sequence.sequence_folder import open_sequence, sequence_identity

    config = config or EstimateConfig()
    if body is not None and config.body_adaptation.enabled:
        # A given body is the subject's: nothing to fit (fast.toml turns the adaptation on).
        config = replace(config, body_adaptation=replace(config.body_adaptation, enabled=False))
    out = Path(out_dir)
    start = time.perf_counter()
    ResultsFolder.refuse_existing(out, resume)
    seq = open_sequence(seq_dir, frames=frames)
    with seq:
        if _shared_pipeline is not None:
            pipeline = _shared_pipeline.fresh_pass(seq)
            pipeline.config = replace(config, preprocess=_shared_pipeline.config.preprocess)
        else:
            pipeline = SingleFramePipeline(library, seq, config, n_jobs=n_jobs)
        settings = {"config": config.to_dict(), "library": pipeline.library.attrs.get("content_sha256")}
        given_body = _given_body(body, config, settings)
        if keypoints2d is not None:
            from mvpose.estimate.keypoint_cue import load_keypoint_cue

            pipeline.keypoint_cue = load_keypoint_cue(keypoints2d, seq.cameras, config.keypoints)
            settings["keypoints2d"] = str(Path(keypoints2d).resolve())
        if start_xy is not None:
            xy = np.asarray(start_xy, dtype=np.float64).reshape(-1)
            if xy.shape != (2,) or not np.isfinite(xy).all():
                raise MvposeError(f"start_xy must be two finite numbers (x, y) in metres, got {start_xy!r}")
            pipeline.start_at(seq, xy)
            settings["start_xy"] = [float(v) for v in xy]
        transition = transition_model_for(pipeline.library, seq.frame_rate)
        identity = RunIdentity(
            "cascade", settings, sequence_identity(seq), seq.frames.start, str(Path(seq_dir).resolve())
        )
        source_h5 = _open_detections(detections_from, pipeline, out / "hypotheses.h5")
        with (
            contextlib.closing(source_h5) if source_h5 is not None else contextlib.nullcontext(),
            ResultsFolder.open(out, identity, resume=resume) as folder,
        ):
            with folder.writing():
                for key, value in (("detection_signature", pipeline.detection_signature()), ("mode", config.mode)):
                    if folder.h5.attrs.get(key) != value:
                        folder.h5.attrs[key] = value
            body_record = None
            if given_body is not None:
                body_record = _use_given_body(pipeline, folder, given_body, body)
            elif config.body_adaptation.enabled:

                def first_pass(stop: int) -> Path:
                    # The same run with the generic body over the frames up to ``stop``, in a folder of its own.
                    sub = out / FIRST_PASS_DIR
                    plain = replace(config, body_adaptation=replace(config.body_adaptation, enabled=False))
                    report = None if body_progress is None else (lambda i, n, _r: body_progress("first pass", i, n))
                    estimate_sequence(
                        seq_dir, library, sub, config=plain, frames=(seq.frames.start, stop),
                        resume=ResultsFolder.has_finished_frames(sub), n_jobs=n_jobs,
                        progress=report,
                        start_xy=start_xy, keypoints2d=keypoints2d, checkpoint_seconds=checkpoint_seconds,
                        _shared_pipeline=pipeline,
                    )  # fmt: skip
                    return sub / "poses.csv"

                def step(name):
                    return None if body_progress is None else (lambda i, n: body_progress(name, i, n))

                try:
                    body_record = _adapted_body(
                        pipeline, folder, seq, config, n_jobs, step("calibration frames"), step("fit"), first_pass
                    )
                except KeyboardInterrupt as exc:
                    if isinstance(exc, RunInterrupted):  # the first pass said what it kept
                        raise
                    kept = (
                        f"the first pass is kept in {out / FIRST_PASS_DIR}; "
                        if ResultsFolder.has_finished_frames(out / FIRST_PASS_DIR) else ""
                    )  # fmt: skip
                    raise RunInterrupted(
                        "stopped while fitting the body to the subject, before the first frame of the main pass; "
                        f"{kept}continue with the same command and --resume (the fit starts again)"
                    ) from None
                if config.body_adaptation.first_pass == "tracked":
                    taken = _reuse_first_pass(folder, pipeline, out / FIRST_PASS_DIR)
                    if taken:
                        body_record = {**body_record, "frames_from_first_pass": taken}
            reference, penalty = _facing_reference(out, config, body_record)
            run = _CascadeRun(
                seq, pipeline, pipeline.config, transition, folder, library=library, source_h5=source_h5,
                detections_from=detections_from, progress=progress, texture_figures=texture_figures,
                checkpoint_seconds=checkpoint_seconds, n_jobs=n_jobs, start=start, body=body_record,
                facing_reference=reference, facing_penalty=penalty,
            )  # fmt: skip
            return run.run()
