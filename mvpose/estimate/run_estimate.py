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

Results folder (docs/contracts.md): ``poses.csv`` / ``poses.trc`` / ``poses.json`` — the best whole trajectory
over the sequence (the final answer); ``poses_online.csv`` / ``poses_online.trc`` — the on-line estimate
(best trajectory at each frame's newest pose, what a live system would report); ``poses_single_frame.csv``
— the best single-frame hypothesis per frame (no temporal integration); ``hypotheses.h5`` — per frame the
trellis nodes (pose, root, score, source, optimised), the stage-wise ranked hypotheses (Fig. 10), the K best
trajectories over the window with their scores (Fig. 14) and the latest texture model; ``run.json`` —
configuration, library identity, versions, per-stage times (Table 4), frame counts.  Frames are appended to
``hypotheses.h5`` as they finish; ``resume`` continues an interrupted run: the finished frames are replayed
into the trellis, the texture model is restored, and predictions are re-drawn with the same per-frame seeds.
"""

from __future__ import annotations

import contextlib
import json
import platform
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpose import __version__
from mvpose.errors import MvposeError
from mvpose.estimate.estimate_config import EstimateConfig
from mvpose.estimate.frames_ahead import FramesAhead, parallel_kernels_threadsafe
from mvpose.estimate.single_frame import STAGES, FrameResult, SingleFramePipeline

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


class UntrainedLibraryWarning(UserWarning):
    """The library holds no trained models; generic stand-ins are used."""


class UncheckedResumeWarning(UserWarning):
    """A resumed results folder records no settings (an older mvpose wrote it), so they cannot be compared."""


def _flat_settings(table, prefix: str = "") -> dict:
    """A nested settings table as {"section.key": value}."""
    out = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update(_flat_settings(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _check_resumed_settings(h5, settings: str, out: Path) -> None:
    """Refuse to resume ``out`` with other settings than those its finished frames were made with.

    ``settings`` (JSON: the configuration table and the library's content hash) is stored in hypotheses.h5;
    a file without it (written before settings were recorded) resumes with a warning.
    """
    old = h5.attrs.get("settings")
    if old is None:
        warnings.warn(
            f"{out}/hypotheses.h5 records no settings (an older mvpose wrote it): its finished frames cannot be "
            "checked against this configuration and library",
            UncheckedResumeWarning,
            stacklevel=3,
        )
        return
    a, b = _flat_settings(json.loads(old)), _flat_settings(json.loads(settings))
    diff = [
        f"{k}: {a.get(k, '(unset)')!r} -> {b.get(k, '(unset)')!r}"
        for k in sorted(set(a) | set(b))
        if a.get(k) != b.get(k)
    ]
    if diff:
        shown = "; ".join(diff[:6]) + (f"; and {len(diff) - 6} more" if len(diff) > 6 else "")
        raise MvposeError(
            f"{out} was started with other settings than these ({shown}); resume it with the configuration and "
            "library it was started with, or choose another --out"
        )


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


def _write_frame(h5, r: FrameResult, online: int | None, trajectories, detections=None) -> None:
    frames = h5.require_group("frames")
    name = f"{r.frame:06d}"
    if name in frames:  # recomputed after a resume that could not replay it
        del frames[name]
    g = frames.create_group(name)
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
    h5.flush()


def _record_wall(h5, frame: int, since: float) -> float:
    """Store and return the seconds since ``since`` (the end of the previous frame) as the frame's
    ``wall_seconds``: decoding, every stage and writing it.  With the next frame prepared ahead the stage
    times overlap, and their sum exceeds this."""
    wall = time.perf_counter() - since
    h5["frames"][f"{frame:06d}"].attrs["wall_seconds"] = wall
    return wall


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
            g["source"][()] if "source" in g else None,
            g["optimised"][()] if "optimised" in g else None,
        )
    return out


def _write_texture(h5, texture, frame: int) -> None:
    """The texture model after ``frame`` into the group ``texture`` (what ``--resume`` restores).

    Written every frame: an array whose shape and type are unchanged is overwritten in place, which costs a
    third of deleting and re-creating it (the model's arrays keep their shapes over a run)."""
    arrays = texture.to_arrays()
    g = h5.require_group("texture")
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
    h5.flush()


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


def transition_model_for(library_path, library, frame_rate: float):
    """The transition model of eq. 17 at ``frame_rate``: the library's trained one, else (with a warning) one fitted
    to the package's procedural motion (mvpose.motion.procedural), which is generic but better than nothing."""
    from mvpose.models.transition_model import TransitionModel

    if library.has("models"):
        from mvpose.models.trained_models import load_models

        model = load_models(library_path).transition
    else:
        from mvpose.motion.procedural import generate_motion

        warnings.warn(
            f"{library_path} has no trained models; temporal integration uses a transition model fitted to "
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
            )
        self.frames_tracked = 0
        self.acquisitions = 0
        #: (frame, mean maps) after the 1st, 6th, 36th, 236th acquisition (Fig. 8 shows frames 15, 20, 50, 250).
        self.snapshots: list[tuple[int, dict]] = []

    def restore_texture(self, h5) -> None:
        if self.texture is not None and "texture" in h5:
            from mvpose.texture.texture_model import TextureModel

            arrays = {k: v[()] for k, v in h5["texture"].items()}
            self.texture = TextureModel.from_arrays(self.pipeline.model, arrays)

    def predictions(self, frame: int):
        if self.mode == "shape-detections" or self.n_predictions <= 0 or self.tracker.length == 0:
            return None
        rng = np.random.default_rng([self.config.temporal.seed, int(frame)])
        pred = self.tracker.predict(self.pipeline.model, self.n_predictions, rng, self.kalman)
        return None if pred is None else (pred.pose, pred.root)

    def texture_hook(self):
        if self.texture is None or not self.texture.has_model:
            return None
        return self.texture.log_likelihood

    def push(self, r: FrameResult):
        from mvpose.temporal.trajectory_tracker import TrellisFrame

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


def _write_texture_figures(out: Path, temporal: _Temporal, ordered: list[FrameResult], best_path: dict) -> None:
    from mvpose.texture.texture_figures import write_progression_figure, write_textured_body_figure

    last = max(best_path)
    r = next(r for r in ordered if r.frame == last)
    j = best_path[last]
    write_textured_body_figure(out / "texture_views.png", temporal.texture, r.pose[j], r.root[j])
    snaps = list(temporal.snapshots)
    if not snaps or snaps[-1][0] != last:
        snaps.append((last, temporal.texture.mean_maps()))
    write_progression_figure(out / "texture_progression.png", snaps)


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
) -> EstimateReport:
    """Run the whole system (``config.mode``, Table 1) over ``frames`` of ``seq_dir``; write the results folder.

    ``texture_figures`` (mode ``full``): also write ``texture_views.png`` (the learned texture model on the
    last pose of the best trajectory, from several viewpoints, Fig. 7) and ``texture_progression.png`` (its
    mean maps after 1, 6, 36 and 236 acquisitions and at the end, Fig. 8).
    ``detections_from``: a results folder (or its hypotheses.h5) of an earlier run on the same sequence with
    the same library and detection settings; its stored detections (after §3.6.1) are reused, so only
    rendering verification onwards runs (how the configurations of Table 1 share one detection pass).
    ``start_xy``: (x, y) m, world floor position of the subject at the first frame; in a scene with several
    people it picks which one to follow (default: the blob nearest to no prior, i.e. the first found).
    """
    import h5py

    from mvpose.export.results_files import write_pose_files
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
        if start_xy is not None:
            xy = np.asarray(start_xy, dtype=np.float64).reshape(-1)
            if xy.shape != (2,) or not np.isfinite(xy).all():
                raise MvposeError(f"start_xy must be two finite numbers (x, y) in metres, got {start_xy!r}")
            pipeline.preprocessor.prior_xy = xy
        transition = transition_model_for(library, pipeline.library, seq.frame_rate)
        temporal = _Temporal(pipeline, config, transition, seq.frame_rate)
        todo = list(seq.frames)
        online: dict[int, int] = {}
        source_h5 = _open_detections(detections_from, pipeline, hyp_path)
        with (
            contextlib.closing(source_h5) if source_h5 is not None else contextlib.nullcontext(),
            h5py.File(hyp_path, "a") as h5,
        ):
            settings = json.dumps(
                {"config": config.to_dict(), "library": pipeline.library.attrs.get("content_sha256")}, sort_keys=True
            )
            done = _read_frames(h5) if resume else {}
            if done and h5.attrs.get("mode", config.mode) != config.mode:
                raise MvposeError(
                    f"{out} was started in mode {h5.attrs['mode']!r}; resume it with the same mode, not {config.mode!r}"
                )
            if done:
                _check_resumed_settings(h5, settings, out)
            h5.attrs["detection_signature"] = pipeline.detection_signature()
            h5.attrs["mode"] = config.mode
            h5.attrs["settings"] = settings
            resumed = len([f for f in todo if f in done])
            results = dict(done)
            replay = True
            # The finished frames at the start are replayed from the file; every frame from the first other
            # one on is computed.  With threads to spare, each is pre-processed two frames ahead on one
            # thread and detected one frame ahead on another, while the frame before it finishes; where
            # numba's threading layer cannot take two threads' parallel kernels only the pre-processing runs
            # ahead (one frame) and the detections run here.
            first = next((i for i, f in enumerate(todo) if f not in done), len(todo))
            computed_frames = set(todo[first:])
            detect_ahead = n_jobs > 1 and parallel_kernels_threadsafe()

            def prepare(f: int, images):
                return pipeline.prepare(f, images, _stored_detections(source_h5, f, detections_from), detect=False)

            ahead = FramesAhead(
                seq.iter_frames(),
                prepare,
                computed_frames.__contains__,
                then=(lambda f, pre: pipeline.detect(pre)) if detect_ahead else None,
                ahead=n_jobs > 1,
            )
            walls = []
            single_frame = config.mode == SINGLE_FRAME_MODE
            with ahead:
                t_last = time.perf_counter()
                for i, (f, images, pre) in enumerate(ahead):
                    if f in done and replay:
                        # Rebuild the trellis from the stored frame (no images needed).
                        r = None
                        if not single_frame:
                            temporal.push(done[f])
                            node = temporal.tracker.online_best()
                            if node is not None:
                                online[f] = node
                    elif single_frame:
                        replay = False
                        r = pipeline.process(f, images, prepared=pre)
                        _write_frame(h5, r, None, None, pipeline.last_detections)
                        results[f] = r
                        walls.append(_record_wall(h5, f, t_last))
                    else:
                        if replay and done:
                            temporal.restore_texture(h5)
                        replay = False
                        t = time.perf_counter()
                        preds = temporal.predictions(f)
                        t_pred = time.perf_counter() - t
                        r = pipeline.process(
                            f, images, predictions=preds, texture=temporal.texture_hook(), prepared=pre
                        )
                        t = time.perf_counter()
                        traj, node = temporal.push(r)
                        r.timings["temporal_integration"] = time.perf_counter() - t
                        r.timings["prediction"] = t_pred
                        t = time.perf_counter()
                        if temporal.update_texture(r, node):
                            _write_texture(h5, temporal.texture, f)
                        r.timings["texture"] = time.perf_counter() - t
                        _write_frame(h5, r, node, traj, pipeline.last_detections)
                        results[f] = r
                        if node is not None:
                            online[f] = node
                        walls.append(_record_wall(h5, f, t_last))
                    if progress is not None:
                        progress(i + 1, len(todo), r)
                    t_last = time.perf_counter()
        ordered = [results[f] for f in todo]
        single = {r.frame: 0 for r in ordered if r.best is not None}
        single_table = _pose_table(ordered, single, seq.frame_rate, pipeline)
        # Without temporal integration the answer is the best single-frame pose of each frame.
        best_path = single if single_frame else temporal.tracker.best_whole_path()
        table = single_table if single_frame else _pose_table(ordered, best_path, seq.frame_rate, pipeline)
        write_pose_files(out, "poses", table, seq.frame_rate, pipeline.model)
        if not single_frame:
            online_table = _pose_table(ordered, online, seq.frame_rate, pipeline)
            write_pose_files(out, "poses_online", online_table, seq.frame_rate, pipeline.model, formats=("csv", "trc"))
        write_pose_files(out, "poses_single_frame", single_table, seq.frame_rate, pipeline.model, formats=("csv",))
        if texture_figures and temporal.texture is not None and temporal.texture.has_model and best_path:
            _write_texture_figures(out, temporal, ordered, best_path)
        computed = [r for f, r in results.items() if f in todo and f not in done]
        stage_seconds = {
            s: float(np.mean([r.timings.get(s, 0.0) for r in computed])) if computed else 0.0
            for s in (STAGES if single_frame else ALL_STAGES)
        }
        elapsed = time.perf_counter() - start
        n_found = int(sum(1 for r in ordered if r.best is not None))
        sources = [int(r.source[j]) for r in ordered if (j := best_path.get(r.frame)) is not None]
        run = {
            "mvpose_version": __version__,
            "python": platform.python_version(),
            "sequence": str(Path(seq_dir).resolve()),
            "library": str(Path(library).resolve()),
            "library_identity": pipeline.library.attrs.get("identity_fingerprint"),
            "library_content_sha256": pipeline.library.attrs.get("content_sha256"),
            # Pose selection's leaf DTs: memory-mapped from the library, or rendered as the frames meet them.
            "library_leaf_dts": "stored" if pipeline.leaf_dts.stored is not None else "rendered on demand",
            "config": config.to_dict(),
            "mode": config.mode,
            "mode_description": MODES.get(config.mode, config.mode),
            "transition_model": {"frame_rate": transition.frame_rate, "sources": list(transition.sources)[:20]},
            "frames": {
                "first": todo[0] if todo else None,
                "count": len(todo),
                "found": n_found,
                "resumed": resumed,
                "computed": len(computed),
                "best_trajectory": len(best_path),
                "best_trajectory_predictions": int(sum(sources)),
            },
            "seconds_per_frame_mean_by_stage": stage_seconds,
            "seconds_per_frame": float(sum(stage_seconds.values())),
            # Decoding included, the first computed frame (cold caches) left out when there are more.
            "wall_seconds_per_frame": float(np.mean(walls[1:] if len(walls) > 1 else walls)) if walls else 0.0,
            "wall_seconds": elapsed,
            "counts_mean_by_stage": {
                s: float(np.mean([r.counts.get(s, 0) for r in computed])) if computed else 0.0
                for s in (*STAGES, "predictions")
            },
        }
        (out / "run.json").write_text(json.dumps(run, indent=2))
    return EstimateReport(
        out, len(todo), n_found, run["seconds_per_frame"], stage_seconds, resumed, config.mode,
        run["wall_seconds_per_frame"],
    )  # fmt: skip
