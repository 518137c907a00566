"""The single-frame cascade of §3.3–3.6.3, wired: one multi-view frame → ranked 3D poses (π, x).

Stages (timed per frame, like the paper's Table 4):

1. pre-processing (§3.3): foreground, volume carving, subject blob, library-scale DTs;
2. hypothesis generation (§3.4.3): hierarchical Bayesian exemplar matching per camera;
3. pose selection (§3.5): eq. 6 ranking, eq. 7 NMS, K_PosSel;
4. exemplar-based verification (§3.6.1): eq. 8 with the other views, triangulation, ψ_corr, K_PosVerEx;
5. rendering verification (§3.6.2): eq. 9 shape term, K_PosVerRdr;
6. local optimisation (§3.6.3) of the K_PosVerRdrOpt best, then re-ranking by eq. 9.

The pipeline object holds what lives across frames (library arrays, matcher,
background models and the tracking prior, the leaf-DT cache); each stage is a
function from arrays to arrays.
"""

from __future__ import annotations

import copy
import json
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from mvpose.body.body_model import BodyModel, load_body_model
from mvpose.body.kinematics import keypoints as body_keypoints
from mvpose.config.schema import to_table
from mvpose.errors import MvposeError
from mvpose.estimate.arm_search import ArmSearch
from mvpose.estimate.estimate_config import EstimateConfig
from mvpose.estimate.facing_twins import other_facing, twin_poses
from mvpose.estimate.preprocess_choice import RobustPreprocessWarning, choose_preprocessing

#: Hypotheses kept per verification stage for the Fig. 10 measure.
STAGE_KEEP = 100
#: How far (log-likelihood) below the leading facing's best the arm search's proposals of the other facing are
#: capped (:meth:`SingleFramePipeline.process`).
FACING_MARGIN = 1e-3
STAGES = (
    "preprocess",
    "matching",
    "selection",
    "exemplar_verification",
    "rendering_verification",
    "optimisation",
    "arm_search",
)


@dataclass(frozen=True, eq=False)
class PreparedFrame:
    """What :meth:`SingleFramePipeline.prepare` made of one frame: its features and, when run, its detections.

    features : the FrameFeatures of pre-processing; cameras_in_view / features_in_view : the cameras with
    features and theirs (None when the subject is not found in two of them); approx_root (3,) m the blob's
    upper-body centre; detections : (pose (N, 13) rad, root (N, 3) m) after exemplar verification, best first
    (None: not run yet); timings / counts : per stage, as in :class:`FrameResult`.
    """

    frame: int
    features: object
    cameras_in_view: list[int]
    features_in_view: list | None
    approx_root: np.ndarray | None
    detections: tuple[np.ndarray, np.ndarray] | None
    timings: dict[str, float]
    counts: dict[str, int]


def _as_detections(detections) -> tuple[np.ndarray, np.ndarray]:
    return (
        np.asarray(detections[0], np.float64).reshape(-1, 13),
        np.asarray(detections[1], np.float64).reshape(-1, 3),
    )


@dataclass
class FrameResult:
    """The cascade's output for one frame: the ranked final poses and per-stage counts and times."""

    frame: int
    found: bool
    pose: np.ndarray  # (K, 13) rad, best first
    root: np.ndarray  # (K, 3) m
    score: np.ndarray  # (K,) log p(O | π, x), eq. 9
    counts: dict[str, int] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    #: Ranked (pose, root) after each verification stage, for the best-of-top-K measure of Fig. 10.
    stages: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    #: (K,) int8 per final hypothesis: 0 = detection (§3.4–3.6), 1 = prediction (§3.7).
    source: np.ndarray | None = None
    #: (K,) bool: the hypothesis went through local optimisation (§3.6.3).
    optimised: np.ndarray | None = None

    def __post_init__(self):
        k = len(self.score)
        if self.source is None:
            self.source = np.zeros(k, np.int8)
        if self.optimised is None:
            self.optimised = np.zeros(k, bool)

    @property
    def best(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        if not self.found or len(self.score) == 0:
            return None
        return self.pose[0], self.root[0], float(self.score[0])


def _full_dt(cf, fill_px: float = 50.0) -> np.ndarray:
    """The library-scale DT of a camera over its whole (scaled) image; ``fill_px`` outside the ROI."""
    w, h = cf.camera.size
    out = np.full((h, w), fill_px, np.float32)
    x0, y0, x1, y1 = cf.roi
    out[y0:y1, x0:x1] = cf.dt[: y1 - y0, : x1 - x0]
    return out


class SingleFramePipeline:
    """Everything the cascade needs for one sequence; :meth:`process` runs one frame."""

    def __init__(
        self,
        library_path,
        sequence,
        config: EstimateConfig,
        *,
        model: BodyModel | None = None,
        n_jobs: int = 1,
        use_plates: bool | None = None,
    ):
        from mvpose.estimate.hierarchical_matching import matcher_from_library
        from mvpose.estimate.pose_selection import LeafDistanceTransforms
        from mvpose.library.build import open_library
        from mvpose.library.exemplars import ExemplarRenderer
        from mvpose.library.leaf_distance_transforms import NoStoredLeafDTsWarning, stored_leaf_distance_transforms
        from mvpose.library.library_config import ExemplarConfig
        from mvpose.render.body_mesh import BodyMesh
        from mvpose.render.rim_vertices import ContourSampler

        self.config = config
        self.model = model or load_body_model()
        #: The body the library was built for: matching, selection and exemplar verification (§3.4-3.6.1) keep it
        #: when :meth:`use_body` gives eq. 9, eq. 10 and the output another.
        self.library_model = self.model
        self.n_jobs = int(n_jobs)
        self.library = open_library(library_path, model=self.model)
        lib = self.library
        self.grid = lib.pose_grid()
        self.tree = lib.exemplar_tree()
        ex = lib.config["exemplars"]
        self.exemplar_config = ExemplarConfig(**ex)
        self.exemplar_size = (self.exemplar_config.width_px, self.exemplar_config.height_px)
        self.library_scale = float(self.exemplar_config.scale_px_per_m)
        self.matcher = matcher_from_library(lib, config.matching)
        self.selection_pdfs = None
        if lib.has("models"):
            from mvpose.models.trained_models import load_models

            self.selection_pdfs = load_models(lib).selection  # the opened library: not opened again
        leaf_renderer = ExemplarRenderer(self.model, self.exemplar_config)
        stored_dts = stored_leaf_distance_transforms(lib, self.tree, leaf_renderer)
        if stored_dts is None:
            warnings.warn(
                f"{library_path} stores no leaf distance transforms (built before they were stored, or with "
                "[build] store_leaf_dts = false): pose selection renders each leaf when it first meets it, which "
                "costs up to 0.5 s in the first frames. The results are the same; `mvpose add-leaf-dts --library "
                f"{library_path}` adds them in seconds.",
                NoStoredLeafDTsWarning,
                stacklevel=2,
            )
        self.leaf_dts = LeafDistanceTransforms(leaf_renderer, self.grid, self.tree, n_threads=n_jobs, stored=stored_dts)
        # Eq. 10's surface samples, spaced in library pixels (the optimisation runs at the library scale).
        self.sampler = ContourSampler.from_model(self.model, config.cascade.opt_contour_spacing_px / self.library_scale)
        # Eq. 9's rendering mesh, tessellated once (not per call).
        self.render_mesh = BodyMesh.from_model(self.model, *config.cascade.rdr_mesh_resolution)
        # The plain pre-processing, or the robust one where the first frames show the plain one defeated.
        choice = choose_preprocessing(
            config.preprocess, sequence, self.library_scale, use_plates=use_plates, n_threads=self.n_jobs
        )
        self.preprocess_choice = choice
        if choice.switched:
            warnings.warn(choice.message(), RobustPreprocessWarning, stacklevel=2)
            self.config = config = replace(config, preprocess=choice.config)
        self._use_plates = use_plates
        self._sequence = sequence
        #: The floor position (2,) m given to :meth:`start_at` (None: the first person-like blob is followed).
        self.start_xy: np.ndarray | None = None
        if choice.preprocessor is not None:
            self.preprocessor = choice.preprocessor
        else:
            self._preprocessor_afresh(sequence)
        m = self.model
        # Root below the blob's top: head top above the torso centre in the generic body.
        self.head_top_above_root = float(m.joint_offsets[1, 2] + m.part_centres[2, 2] + m.sq_params[2, 2])
        self.n_poses = int(self.grid.n_poses)
        #: Full-resolution cameras of the sequence (texture sampling, §3.8).
        self.full_cameras = list(sequence.cameras)
        self.last_features = None
        self.last_full_cameras = None
        self.last_full_images = None
        self.last_detections = None
        #: The 2D keypoint cue (:class:`~mvpose.estimate.keypoint_cue.KeypointCue`) or None.
        self.keypoint_cue = None
        self.last_keypoints = None
        self.last_cameras_in_view: list[int] = []

    def fresh_pass(self, sequence) -> SingleFramePipeline:
        """A pipeline for another pass over ``sequence`` from its first frame: the same opened library, tree,
        matcher, leaf-DT cache, meshes and settings (nothing read again), a pre-processor of its own (its
        background models and tracking prior start afresh) and no 2D keypoint cue (silhouettes only)."""
        other = copy.copy(self)
        other._sequence = sequence
        other.preprocessor = self.config.preprocess.preprocessor(sequence, self.library_scale, n_threads=self.n_jobs)
        other.keypoint_cue = None
        other.last_features = other.last_full_cameras = other.last_full_images = None
        other.last_detections = other.last_keypoints = None
        other.last_cameras_in_view = []
        return other

    def start_at(self, sequence, xy) -> None:
        """Follow the subject nearest the floor position ``xy`` (2,) m from the first frame on: the tracking prior
        of pre-processing (a pre-processor that has done frames ahead is built afresh first, so they see it)."""
        if self.preprocessor.frames_ahead:
            self._preprocessor_afresh(sequence)
        self.start_xy = np.asarray(xy, dtype=np.float64).reshape(2)
        self.preprocessor.prior_xy = self.start_xy.copy()

    def _preprocessor_afresh(self, sequence) -> None:
        self.preprocessor = self.config.preprocess.preprocessor(
            sequence, self.library_scale, use_plates=self._use_plates, n_threads=self.n_jobs
        )
        if self.start_xy is not None:
            self.preprocessor.prior_xy = self.start_xy.copy()

    def use_body(self, model: BodyModel) -> None:
        """Estimate with ``model`` from now on: rendering verification (eq. 9), local optimisation (eq. 10), the 2D
        keypoint cue, temporal predictions, texture and the output keypoints; the detections (§3.4-3.6.1) keep the
        library's body (:attr:`library_model`).  ``model`` has the parts of the generic body (e.g. an adapted one,
        :mod:`mvpose.estimate.body_adaptation`)."""
        from mvpose.render.body_mesh import BodyMesh
        from mvpose.render.rim_vertices import ContourSampler

        cas = self.config.cascade
        self.model = model
        self.sampler = ContourSampler.from_model(model, cas.opt_contour_spacing_px / self.library_scale)
        self.render_mesh = BodyMesh.from_model(model, *cas.rdr_mesh_resolution)

    @property
    def arm_search(self) -> ArmSearch:
        """The arm search (:mod:`mvpose.estimate.arm_search`) of the current body model and settings."""
        cached = getattr(self, "_arm_search", None)
        if cached is None or cached.model is not self.model:
            cas = self.config.cascade
            cached = ArmSearch(self.model, self.render_mesh, cap_px=cas.arm_search_cap_px, keep=cas.arm_search_keep,
                               n_threads=self.n_jobs)  # fmt: skip
            self._arm_search = cached
        return cached

    def _optimise_some(self, sel, pose, root, score, source, verify, sub):
        """Candidates ``sel`` refined by the local optimisation (§3.6.3) and scored by eq. 9 again, first and
        ranked among themselves, the others after them as they were; with the flags of the refined ones."""
        opt_pose, opt_root = self.optimise(pose[sel], root[sel])
        again = verify(opt_pose, opt_root, None, sub, k_keep=sel.size)
        rest = np.setdiff1d(np.arange(len(score)), sel)
        optimised = np.zeros(len(score), dtype=bool)
        optimised[: sel.size] = True
        return (np.concatenate([again.pose, pose[rest]]), np.concatenate([again.root, root[rest]]),
                np.concatenate([again.score, score[rest]]), np.concatenate([source[sel][again.order], source[rest]]),
                optimised)  # fmt: skip

    def _empty(self, frame: int, timings: dict, counts: dict) -> FrameResult:
        return FrameResult(frame, False, np.zeros((0, 13)), np.zeros((0, 3)), np.zeros(0), counts, timings)

    def process(
        self,
        frame: int,
        images: list[np.ndarray],
        *,
        predictions: tuple[np.ndarray, np.ndarray] | None = None,
        texture: Callable[[list, list, np.ndarray, np.ndarray], np.ndarray] | None = None,
        detections: tuple[np.ndarray, np.ndarray] | None = None,
        prepared: PreparedFrame | None = None,
        keypoints: np.ndarray | None = None,
    ) -> FrameResult:
        """Run the cascade on one multi-view frame.

        ``predictions`` : (pose (P, 13) rad, root (P, 3) m) predicted from the trajectories of the previous frames
        (§3.7); they join the detections before rendering verification (Fig. 1) and are marked ``source = 1`` in
        the result.  ``texture`` : ``texture(images, cameras, poses, roots) -> (N,)`` log p_T of eq. 9 (§3.8),
        with the full-resolution images and cameras of the cameras that see the subject; None: shape only.
        ``detections`` : (pose, root) of this frame's exemplar-verified detections from an earlier run with the
        same library and detection settings (see :func:`detection_signature`); matching, selection and exemplar
        verification are then skipped.  ``prepared`` : what :meth:`prepare` returned for this frame (run ahead,
        :mod:`mvpose.estimate.frames_ahead`; stored detections then go to :meth:`prepare`); None: prepare it
        here (with ``detections``).  ``keypoints`` : this frame's 2D detections (C, 7, 3) from
        :attr:`keypoint_cue` (:meth:`~mvpose.estimate.keypoint_cue.KeypointCue.frame`): their triangulated poses
        join the candidates and their term joins eq. 9's score; None: the paper's cascade.
        """
        cas = self.config.cascade
        self.last_features = None
        self.last_keypoints = None
        self.last_full_cameras = None
        self.last_full_images = None
        self.last_detections = None
        if prepared is None:
            prepared = self.prepare(frame, images, detections)
        elif prepared.frame != frame:
            raise ValueError(f"prepared holds frame {prepared.frame}, not frame {frame}")
        prepared = self.detect(prepared)  # prepared with detect=False: the detections run here
        timings = dict(prepared.timings)
        counts = dict(prepared.counts)
        pred_pose = np.zeros((0, 13)) if predictions is None else np.asarray(predictions[0], np.float64).reshape(-1, 13)
        pred_root = np.zeros((0, 3)) if predictions is None else np.asarray(predictions[1], np.float64).reshape(-1, 3)
        if prepared.features_in_view is None:
            return self._empty(frame, timings, counts)
        sub = prepared.features_in_view
        usable = prepared.cameras_in_view
        self.last_features = sub
        self.last_full_cameras = [self.full_cameras[c] for c in usable]
        self.last_full_images = [images[c] for c in usable]
        ver_pose, ver_root = prepared.detections
        self.last_detections = (ver_pose, ver_root)
        stages = {}
        if len(ver_pose):
            stages["exemplar_verification"] = (ver_pose[:STAGE_KEEP], ver_root[:STAGE_KEEP])
        if len(ver_pose) + len(pred_pose) == 0:
            return self._empty(frame, timings, counts)

        if keypoints is None and self.keypoint_cue is not None:
            keypoints = self.keypoint_cue.frame(frame)
        cue = self.keypoint_cue if keypoints is not None else None
        self.last_keypoints = keypoints if cue is not None else None
        self.last_cameras_in_view = list(usable)
        if cue is not None:
            t = time.perf_counter()
            kp_pose, kp_root = cue.hypotheses(self.model, keypoints)
            ver_pose, ver_root = np.concatenate([kp_pose, ver_pose]), np.concatenate([kp_root, ver_root])
            counts["keypoint_hypotheses"] = len(kp_pose)
            timings["keypoint_hypotheses"] = time.perf_counter() - t
        n_twins = min(int(cas.facing_twins), len(ver_pose))
        if n_twins > 0:
            ver_pose = np.concatenate([ver_pose, twin_poses(ver_pose[:n_twins])])
            ver_root = np.concatenate([ver_root, ver_root[:n_twins]])
            counts["facing_twins"] = n_twins
        cand_pose = np.concatenate([ver_pose, pred_pose])
        cand_root = np.concatenate([ver_root, pred_root])
        cand_source = np.concatenate([np.zeros(len(ver_pose), np.int8), np.ones(len(pred_pose), np.int8)])
        counts["predictions"] = len(pred_pose)
        tex = None
        if texture is not None or cue is not None:
            full_images = self.last_full_images
            full_cameras = self.last_full_cameras
            model = self.model

            def tex(p, r):
                total = np.zeros(len(p)) if texture is None else texture(full_images, full_cameras, p, r)
                if cue is not None:
                    total = total + cue.log_likelihood(model, keypoints, p, r)
                return total

        t = time.perf_counter()
        # Eq. 9 with this frame's features, texture hook and edge setting, for the candidates and again after
        # the local optimisation.
        verify = self.verifier(tex)
        rdr = verify(cand_pose, cand_root, None, sub, k_keep=cas.k_pos_ver_rdr)
        timings["rendering_verification"] = time.perf_counter() - t
        counts["rendering_verification"] = len(rdr.order)
        stages["rendering_verification"] = (rdr.pose[:STAGE_KEEP], rdr.root[:STAGE_KEEP])

        pose, root, score = rdr.pose, rdr.root, rdr.score
        source = cand_source[rdr.order]
        t = time.perf_counter()
        optimised = np.zeros(len(score), dtype=bool)
        k_opt = min(cas.k_pos_ver_rdr_opt, len(score))
        sel = np.arange(k_opt)
        if k_opt > 0 and cas.facing_twins > 0:
            # The best candidate of the other facing is optimised too, so both facings leave this frame refined.
            away = np.flatnonzero(other_facing(pose[0], pose))
            if away.size and away[0] >= k_opt:
                sel = np.append(sel, away[0])
        if sel.size > 0:
            pose, root, score, source, optimised = self._optimise_some(sel, pose, root, score, source, verify, sub)
            order = np.argsort(-score, kind="stable")
            pose, root, score = pose[order], root[order], score[order]
            source, optimised = source[order], optimised[order]
        timings["optimisation"] = time.perf_counter() - t
        counts["optimisation"] = int(sel.size)
        stages["optimisation"] = (pose[:STAGE_KEEP], root[:STAGE_KEEP])

        n_arm = min(int(cas.arm_search_hypotheses), len(score))
        if n_arm > 0:
            t = time.perf_counter()
            # The best candidates of each facing get new arms: the search's free arms fit a body turned round
            # about as well as the right one, so searching one facing only would hand it the frame.
            away = other_facing(pose[0], pose)
            parents = np.concatenate([np.flatnonzero(~away)[:n_arm], np.flatnonzero(away)[:n_arm]])
            prop = self.arm_search.propose(sub, pose[parents], root[parents])
            arm = verify(prop.pose, prop.root, None, sub, k_keep=len(prop.pose))
            n_ref = min(int(cas.arm_search_optimise), len(arm.score))
            a_pose, a_root, a_score = arm.pose, arm.root, arm.score
            a_source = source[parents[prop.parent[arm.order]]]
            a_opt = np.zeros(len(a_score), dtype=bool)
            if n_ref > 0:
                a_pose, a_root, a_score, a_source, a_opt = self._optimise_some(
                    np.arange(n_ref), a_pose, a_root, a_score, a_source, verify, sub
                )
            # The search proposes arms, not a facing: with free arms a body turned round explains the
            # silhouettes about as well, so its proposals may not lift the other facing above the best of the
            # facing the cascade chose (both stay in the trellis, where the motion and texture decide).
            a_away = other_facing(pose[0], a_pose)
            lead_best = max(float(score[0]), float(np.max(a_score[~a_away], initial=-np.inf)))
            a_score = np.where(a_away, np.minimum(a_score, lead_best - FACING_MARGIN), a_score)
            pose = np.concatenate([pose, a_pose])
            root = np.concatenate([root, a_root])
            score = np.concatenate([score, a_score])
            source = np.concatenate([source, a_source])
            optimised = np.concatenate([optimised, a_opt])
            order = np.argsort(-score, kind="stable")[: max(cas.k_pos_ver_rdr, 1)]
            pose, root, score = pose[order], root[order], score[order]
            source, optimised = source[order], optimised[order]
            timings["arm_search"] = time.perf_counter() - t
            counts["arm_search"] = len(prop.pose)
            stages["arm_search"] = (pose[:STAGE_KEEP], root[:STAGE_KEEP])
        return FrameResult(frame, True, pose, root, score, counts, timings, stages, source, optimised)

    def prepare(
        self,
        frame: int,
        images: list[np.ndarray],
        detections: tuple[np.ndarray, np.ndarray] | None = None,
        *,
        detect: bool = True,
    ) -> PreparedFrame:
        """The frame-local stages of one frame: pre-processing (§3.3) and the detections (§3.4.3–3.6.1).

        ``detections`` : stored detections of this frame (as :meth:`process` takes them), used instead of
        matching, selection and exemplar verification; ``detect`` False leaves those to :meth:`process`.
        Frames must come in order, each once (the background models, the tracking prior and the leaf-DT
        cache carry over); nothing here depends on what :meth:`process` found for earlier frames, so the next
        frame can be prepared while this one finishes (:mod:`mvpose.estimate.frames_ahead`).
        """
        timings: dict[str, float] = {}
        counts: dict[str, int] = {}
        t = time.perf_counter()
        ahead = self.preprocessor.frames_ahead
        if ahead and frame != ahead[0]:
            # The probe's frames (preprocess_choice) are not where this pass starts: pre-process afresh from here.
            self._preprocessor_afresh(self._sequence)
        ff = self.preprocessor.process(frame, images)
        timings["preprocess"] = time.perf_counter() - t
        usable = [c for c, cf in enumerate(ff.cameras) if cf is not None]
        if not ff.found or len(usable) < 2:
            return PreparedFrame(frame, ff, usable, None, None, None, timings, counts)
        sub = [ff.cameras[c] for c in usable]
        approx_root = np.array([*ff.subject.ground_xy, max(ff.subject.height - self.head_top_above_root, 0.5)])
        found = None
        if detections is not None:
            found = _as_detections(detections)
            counts["exemplar_verification"] = len(found[0])
        prepared = PreparedFrame(frame, ff, usable, sub, approx_root, found, timings, counts)
        return self.detect(prepared) if detect else prepared

    def detect(self, prepared: PreparedFrame) -> PreparedFrame:
        """``prepared`` (from :meth:`prepare` with ``detect=False``) with its detections (§3.4.3–3.6.1) run.

        Unchanged when it has them already (stored detections) or has no features.  Frames must come in
        order, each once (the leaf-DT cache carries over); nothing here touches the pre-processor, so the
        frame after can be pre-processed meanwhile (:mod:`mvpose.estimate.frames_ahead`).
        """
        if prepared.detections is not None or prepared.features_in_view is None:
            return prepared
        timings = dict(prepared.timings)
        counts = dict(prepared.counts)
        found = self._detect(prepared.features_in_view, prepared.approx_root, timings, counts)
        return replace(prepared, detections=found, timings=timings, counts=counts)

    def _detect(self, sub, approx_root, timings, counts) -> tuple[np.ndarray, np.ndarray]:
        """Hypothesis generation, pose selection and exemplar verification (§3.4.3–3.6.1): the detections."""
        from mvpose.estimate.exemplar_verification import verify_by_exemplars
        from mvpose.estimate.pose_selection import select_poses

        cas = self.config.cascade
        none = (np.zeros((0, 13)), np.zeros((0, 3)))
        t = time.perf_counter()
        matches = self.matcher.match_cameras(
            [cf.dt for cf in sub], [(0, 0, cf.dt.shape[1], cf.dt.shape[0]) for cf in sub], n_jobs=self.n_jobs
        )
        timings["matching"] = time.perf_counter() - t
        counts["matching"] = int(sum(len(m) for m in matches))
        if counts["matching"] == 0:
            return none
        t = time.perf_counter()
        cands = select_poses(
            matches,
            sub,
            tree=self.tree,
            grid=self.grid,
            model=self.library_model,
            leaf_dts=self.leaf_dts,
            exemplar_size=self.exemplar_size,
            approx_root=approx_root,
            pdfs=self.selection_pdfs,
            k_pos_sel=cas.k_pos_sel,
            u_pos_sel_cm=cas.u_pos_sel_cm,
            n_threads=self.n_jobs,
        )
        timings["selection"] = time.perf_counter() - t
        counts["selection"] = len(cands)
        if len(cands) == 0:
            return none
        t = time.perf_counter()
        ver = verify_by_exemplars(
            cands,
            sub,
            grid=self.grid,
            tree=self.tree,
            model=self.library_model,
            approx_root=approx_root,
            config=cas,
            exemplar_size=self.exemplar_size,
            depth_samples=cas.ex_depth_samples,
            depth_range_m=cas.ex_depth_range_m,
            search_px=cas.ex_search_px,
            n_threads=self.n_jobs,
            contours=self.matcher.contours,
        )
        timings["exemplar_verification"] = time.perf_counter() - t
        counts["exemplar_verification"] = len(ver)
        return np.asarray(ver.pose, np.float64).reshape(-1, 13), np.asarray(ver.root, np.float64).reshape(-1, 3)

    def verifier(self, texture: Callable | None = None) -> Callable:
        """Eq. 9 as this pipeline scores it: ``verify(poses, roots, None, features, k_keep=K)`` ->
        :class:`~mvpose.estimate.rendering_verification.RenderVerification` with the run's mesh, edge margin,
        chamfer cap and threads; ``texture(poses, roots) -> (N,)`` log-likelihood added (None: shape only)."""
        from mvpose.estimate.rendering_verification import verify_by_rendering

        cas = self.config.cascade
        return partial(
            verify_by_rendering,
            self.model,
            mesh=self.render_mesh,
            texture=texture,
            margin_px=None if cas.rdr_edge_margin_px < 0 else cas.rdr_edge_margin_px,
            truncate_px=cas.rdr_chamfer_truncation_px if cas.rdr_chamfer_truncation_px > 0 else None,
            n_threads=self.n_jobs,
        )

    def optimise(self, pose: np.ndarray, root: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local optimisation (§3.6.3) of poses (K, 13) / roots (K, 3) against the last processed frame."""
        if self.last_features is None:
            raise MvposeError("optimise: no frame with features has been processed")
        return self.optimise_on(self.last_features, pose, root, self.last_keypoints)

    def optimise_on(
        self, sub, pose: np.ndarray, root: np.ndarray, keypoints: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Local optimisation (§3.6.3) of poses (K, 13) rad / roots (K, 3) m against the features ``sub`` (the
        cameras in view, as :meth:`prepare` gives them); ``keypoints`` the 2D detections of the frame
        :meth:`process` saw last, whose cameras in view they index, for the keypoint cue (None: silhouettes only)."""
        from mvpose.estimate.local_optimisation import optimise_candidates

        pose = np.asarray(pose, np.float64).reshape(-1, 13)
        root = np.asarray(root, np.float64).reshape(-1, 3)
        cams = [cf.camera for cf in sub]
        dts = [_full_dt(cf) for cf in sub]
        cas = replace(self.config.cascade, k_pos_ver_rdr_opt=len(pose))
        kp = None
        if self.keypoint_cue is not None and keypoints is not None:
            kp = self.keypoint_cue.optimisation_targets(
                self.model, keypoints, pose, root, cams, self.last_cameras_in_view
            )
        results = optimise_candidates(
            self.model, pose, root, cams, dts, self.sampler, cas, n_threads=self.n_jobs, keypoints=kp
        )
        return np.array([r.pose for r in results]).reshape(-1, 13), np.array([r.root for r in results]).reshape(-1, 3)

    def detection_signature(self) -> str:
        """What the detections (§3.4.3–3.6.1) depend on: library identity and the settings of those stages."""
        cas = self.config.cascade
        sig = {
            "library": self.library.attrs.get("content_sha256"),
            "preprocess": to_table(self.config.preprocess),
            "matching": to_table(self.config.matching),
            "selection": [cas.u_pos_sel_cm, cas.k_pos_sel, cas.u_pos_ver_ex_cm, cas.k_pos_ver_ex],
            "trained": self.selection_pdfs is not None,
        }
        return json.dumps(sig, sort_keys=True)

    def keypoints(self, pose: np.ndarray, root: np.ndarray) -> np.ndarray:
        return body_keypoints(self.model, pose, root)
