"""Arm search: each arm of a hypothesis searched densely against the silhouettes, its torso and head held.

The cascade's candidates come from the library's pose grid (Table 5) through exemplar matching, and the
local optimisation of §3.6.3 only moves them downhill on eq. 10, the model → image half of the chamfer.  An
arm the grid did not propose (raised over the head, spread level, reaching across) is therefore lost for good:
an arm hanging inside the torso's silhouette costs eq. 10 nothing, and eq. 9 only a capped amount for the
unexplained raised arm, so the estimate keeps its arms down (``mvpose check-objective``: most frames of such
footage are *search* failures, eq. 9 prefers the reference's arms to the estimate's).

This stage leaves the grid for the arms.  The two arms hang off the torso independently, so each one's four
angles (φs, θs, ψs, θe) can be searched on their own, densely, with the hypothesis's torso, head and other arm
held.  The search does not render: per camera it draws the arm as three capsules (upper arm, forearm, hand;
radii from the body model's superquadrics) and scores it against the camera's subject mask at the library
scale with a symmetric, capped cost, the counterpart of eq. 9's chamfer for one limb:

    cost(arm) = Σ_c [ mean over the residual foreground pixels p of min(d(p, this arm ∪ other arm), cap)
                    + mean over points along the arm's axis of min(distance to the foreground, cap) ]   (px)

The residual pixels are the camera's foreground that the torso, neck and head of the hypothesis (rendered
without arms, grown by 1 px) do not cover, above the torso's lower end (the hips and legs are not the arms').
The first term asks the arms to explain the foreground the torso leaves, the second keeps the arm on the
foreground.

A coarse grid over :data:`ARM_BOUNDS` is refined around its best distinct cells, halving the step each time.
The left arm goes first, against its half of each view (split by the projected torso axis, so that one arm does
not claim both arms' foreground); then the right arm with the new left held; then the left again with the new
right.  The hypothesis's own arm is a candidate in every round, so an arm moves only where that lowers the cost.
The best arms and a few runners-up per side (at least ``MIN_SEPARATION_M`` apart at the elbow or wrist) become
new candidates that eq. 9 then scores beside the others
(:meth:`mvpose.estimate.single_frame.SingleFramePipeline.process`), so this stage only proposes: the ranking
stays the paper's.  docs/arm_search.md gives the measurements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from mvpose.body import _kinematics_kernels as _kin
from mvpose.body.body_model import BodyModel
from mvpose.body.kinematics import keypoints as body_keypoints
from mvpose.estimate import _arm_search_kernels as _k
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.rasterize import render_silhouette
from mvpose.thread_jobs import map_in_threads

#: The search's bounds (degrees) on φs, θs, ψs, θe: the pose grid's twist range (Table 5, ψs −80…100°) widened
#: a little, not the IK's (:data:`~mvpose.motion.retarget.ANGLE_BOUNDS`, ψs −150…180°).  With the IK's twist a
#: forearm can point anywhere, so the arms of a body turned round fit as well as the right ones and the search
#: would take the facing from the evidence (on the real trial it turned every frame round).
ARM_BOUNDS = np.radians(np.array([[-60.0, 180.0], [0.0, 180.0], [-90.0, 110.0], [0.0, 150.0]]))
#: Angle indices (eq. 3 order) of each arm: φs, θs, ψs, θe.
ARM_ANGLES = (np.arange(5, 9), np.arange(9, 13))
#: Keypoint indices (shoulder, elbow, wrist) of each arm in :func:`mvpose.body.kinematics.keypoints`.
ARM_KEYPOINTS = ((2, 3, 4), (5, 6, 7))
#: Parts drawn as the hypothesis's core (torso, neck, head) when the residual foreground is found.
CORE_PARTS = 3
#: Two proposals of one arm count as distinct when the elbow or the wrist differ by at least this much (m).
MIN_SEPARATION_M = 0.08
#: Points per segment where the model → image term reads the distance to the foreground.
AXIS_SAMPLES = 5
#: Coarse grid step per arm angle (degrees): φs, θs, ψs, θe.
COARSE_STEP_DEG = (30.0, 30.0, 50.0, 37.5)
#: Distinct coarse cells refined, and refinement levels (each halves the step, 3 values per angle).
REFINE_SEEDS = 4
REFINE_LEVELS = 3
#: Candidates scored per thread job.
CHUNK = 160


def coarse_arm_grid(step_deg=COARSE_STEP_DEG) -> np.ndarray:
    """(G, 4) arm angles (rad) on a regular grid over the anatomical bounds; a straight elbow (θe = 0) gets one
    twist only and an arm straight down (θs = 0) one azimuth only, since the others give the same arm."""
    lo, hi = ARM_BOUNDS[:, 0], ARM_BOUNDS[:, 1]
    axes = []
    for j in range(4):
        step = math.radians(step_deg[j])
        n = math.floor((hi[j] - lo[j]) / step + 1e-9) + 1
        axes.append(lo[j] + step * np.arange(n))
    phi, theta, psi, elbow = (a.ravel() for a in np.meshgrid(*axes, indexing="ij"))
    keep = ~((elbow == lo[3]) & (psi != axes[2][0])) & ~((theta == lo[1]) & (phi != axes[0][0]))
    return np.ascontiguousarray(np.stack([phi[keep], theta[keep], psi[keep], elbow[keep]], axis=1))


def _local_grid(centre: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(81, 4) the 3^4 arm angles around ``centre`` at ± ``step``, clipped to the bounds."""
    offs = np.stack(np.meshgrid(*([np.array([-1.0, 0.0, 1.0])] * 4), indexing="ij"), axis=-1).reshape(-1, 4)
    return np.clip(centre[None, :] + offs * step[None, :], ARM_BOUNDS[:, 0], ARM_BOUNDS[:, 1])


def core_mesh(mesh: BodyMesh) -> BodyMesh:
    """The torso, neck and head of ``mesh`` (parts 0–2, which come first in :meth:`BodyMesh.from_model`)."""
    v_keep = mesh.vertex_part < CORE_PARTS
    t_keep = mesh.triangle_part < CORE_PARTS
    n_v = int(np.count_nonzero(v_keep))
    if not (np.all(v_keep[:n_v]) and np.all(mesh.triangles[t_keep] < n_v)):
        raise ValueError("core_mesh: the torso, neck and head must be the mesh's first vertices")
    return BodyMesh(mesh.vertices[:n_v], mesh.vertex_part[:n_v], mesh.triangles[t_keep],
                    mesh.triangle_part[t_keep], CORE_PARTS)  # fmt: skip


@dataclass(frozen=True, eq=False)
class _CameraMasks:
    """One camera's subject mask at the library scale, as the search reads it."""

    camera: object  # PinholeCamera of the features (library scale, full image pixels)
    region_camera: object  # the same restricted to the ROI
    origin: np.ndarray  # (2,) ROI origin (px)
    mask: np.ndarray  # (h, w) bool foreground
    outside_dt: np.ndarray  # (h, w) float32 px to the nearest foreground pixel


@dataclass(frozen=True)
class ArmProposals:
    """New candidates of :meth:`ArmSearch.propose`: poses (K, 13) rad, roots (K, 3) m, the index of the
    hypothesis each one came from (K,), and its arm cost (K,) px (lower is better)."""

    pose: np.ndarray
    root: np.ndarray
    parent: np.ndarray
    cost: np.ndarray


class ArmSearch:
    """The arm search of one pipeline: the body, its core mesh, and the search's settings.

    ``cap_px`` caps every distance of the cost (library px); ``max_residual_px`` residual pixels at most per
    camera and hypothesis (a regular subsample beyond); ``keep`` proposals per arm (the best and runners-up).
    """

    def __init__(self, model: BodyModel, mesh: BodyMesh, *, cap_px: float = 5.0, max_residual_px: int = 120,
                 keep: int = 3, n_threads: int = 1):  # fmt: skip
        if cap_px <= 0 or max_residual_px < 1 or keep < 1:
            raise ValueError(f"ArmSearch: cap_px > 0, max_residual_px >= 1, keep >= 1; got {cap_px}, "
                             f"{max_residual_px}, {keep}")  # fmt: skip
        self.model = model
        self.core = core_mesh(mesh)
        self.cap = float(cap_px)
        self.max_residual = int(max_residual_px)
        self.keep = int(keep)
        self.n_threads = max(1, int(n_threads))
        self.grid = self._distinct_arms(coarse_arm_grid())
        self.fine_step = np.radians(np.asarray(COARSE_STEP_DEG)) / 2.0
        p = model.sq_params
        # Capsule radii (m): the mean of each arm part's two cross-section semi-axes.
        self.radii_m = np.array([0.5 * (p[k, 0] + p[k, 1]) for k in (3, 4, 5)])
        # The hand's far end beyond the wrist (m), along the forearm.
        self.hand_m = float(-model.part_centres[5, 2] + p[5, 2])

    def _distinct_arms(self, arms: np.ndarray) -> np.ndarray:
        """``arms`` (G, 4) without those that place the elbow and wrist where an earlier one does (the poles of
        the shoulder's angles give the same arm for several angle sets)."""
        pose = np.radians(np.array([90.0, 90.0, 0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 10.0, 0.0, 5.0, 0.0, 10.0]))
        poses = np.repeat(pose[None], len(arms), axis=0)
        poses[:, ARM_ANGLES[0]] = arms
        kp = body_keypoints(self.model, poses, np.zeros((len(arms), 3)))
        _, first = np.unique(np.round(kp[:, 3:5].reshape(len(arms), -1), 3), axis=0, return_index=True)
        return np.ascontiguousarray(arms[np.sort(first)])

    # --- per frame -------------------------------------------------------------------------------------------
    def cameras(self, features) -> list[_CameraMasks]:
        """The per-camera masks of one frame's features (the cameras in view, :class:`CameraFeatures`)."""
        from mvpose.estimate.rendering_verification import _region_camera

        out = []
        for cf in features:
            mask = np.asarray(cf.mask) > 0
            dt = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 3).astype(np.float32)
            x0, y0, x1, y1 = (int(v) for v in cf.roi)
            out.append(_CameraMasks(cf.camera, _region_camera(cf.camera, (x0, y0, x1, y1)),
                                    np.array([x0, y0], np.float64), mask, dt))  # fmt: skip
        return out

    # --- per hypothesis --------------------------------------------------------------------------------------
    def _residual(self, cams, transforms) -> tuple[np.ndarray, np.ndarray]:
        pts, starts = [], [0]
        kernel = np.ones((3, 3), np.uint8)
        # The torso's lower and upper ends (world): foreground below the lower one (hips, legs) is not the arms'.
        a3 = self.model.sq_params[0, 2]
        ends = (transforms[0] @ np.array([[0.0, 0.0, -a3, 1.0], [0.0, 0.0, a3, 1.0]]).T).T[:, :3]
        for cm in cams:
            core = render_silhouette(self.core, transforms[:CORE_PARTS], cm.region_camera, mask_only=True).mask
            core = cv2.dilate(core, kernel) > 0
            ys, xs = np.nonzero(cm.mask & ~core)
            lo, up = cm.camera.project(ends) - cm.origin
            above = (xs - lo[0]) * (up[0] - lo[0]) + (ys - lo[1]) * (up[1] - lo[1]) > 0.0
            xs, ys = xs[above], ys[above]
            if xs.size > self.max_residual:
                sel = np.linspace(0, xs.size - 1, self.max_residual).astype(np.int64)
                xs, ys = xs[sel], ys[sel]
            pts.append(np.stack([xs, ys], axis=1).astype(np.float64))
            starts.append(starts[-1] + xs.size)
        return np.ascontiguousarray(np.concatenate(pts)), np.asarray(starts, np.int64)

    def _project(self, cams, poses, roots, side) -> tuple[np.ndarray, np.ndarray]:
        """(N, C, 4, 2) ROI pixels of shoulder, elbow, wrist, hand tip and (N, C, 3) capsule radii (px)."""
        m = self.model
        kp = np.empty((len(poses), 8, 3))
        _kin.keypoints_serial(np.ascontiguousarray(poses), np.ascontiguousarray(roots), m.part_centres,
                              m.joint_offsets, m.limb_lengths, kp)  # fmt: skip
        s, e, w = ARM_KEYPOINTS[side]
        fore = kp[:, w] - kp[:, e]
        fore /= np.maximum(np.linalg.norm(fore, axis=1, keepdims=True), 1e-9)
        pts = np.stack([kp[:, s], kp[:, e], kp[:, w], kp[:, w] + self.hand_m * fore], axis=1)  # (N, 4, 3)
        n = len(poses)
        joints = np.empty((n, len(cams), 4, 2))
        radii = np.empty((n, len(cams), 3))
        flat = pts.reshape(-1, 3)
        for c, cm in enumerate(cams):
            joints[:, c] = (cm.camera.project(flat) - cm.origin).reshape(n, 4, 2)
            depth = np.maximum(cm.camera.depth(flat).reshape(n, 4), 1e-3)
            seg_depth = 0.5 * (depth[:, :3] + depth[:, 1:])
            radii[:, c] = self.radii_m[None, :] * cm.camera.fx / seg_depth
        return joints, radii, kp

    def _score(self, cams, dt_stack, dt_size, residual, starts, d_other, poses, roots, side):
        joints, radii, kp = self._project(cams, poses, roots, side)
        out = np.empty(len(poses))
        chunks = [(a, min(a + CHUNK, len(poses))) for a in range(0, len(poses), CHUNK)]

        def job(ab):
            _k.score_arm_candidates(joints, radii, residual, starts, d_other, dt_stack, dt_size, self.cap,
                                    AXIS_SAMPLES, ab[0], ab[1], out)  # fmt: skip

        map_in_threads(job, chunks, self.n_threads)
        _, e, w = ARM_KEYPOINTS[side]
        return out, kp[:, [e, w]]

    def _distinct(self, order, places, k) -> list[int]:
        """The first ``k`` of ``order`` whose elbow or wrist (places (N, 2, 3)) is ≥ MIN_SEPARATION_M from
        every one taken before."""
        taken: list[int] = []
        for i in order:
            if all(np.max(np.linalg.norm(places[i] - places[j], axis=1)) >= MIN_SEPARATION_M for j in taken):
                taken.append(int(i))
                if len(taken) == k:
                    break
        return taken

    def _own_side(self, cams, residual, starts, pose, root, side) -> np.ndarray:
        """(R,) bool: residual pixels on ``side``'s half of each view, split by the projected torso axis (the
        half where that side's shoulder projects)."""
        from mvpose.body.kinematics import forward_kinematics

        t = forward_kinematics(self.model, pose[None], root[None]).part_transforms[0, 0]
        a3 = self.model.sq_params[0, 2]
        axis = (t @ np.array([[0.0, 0.0, -a3, 1.0], [0.0, 0.0, a3, 1.0]]).T).T[:, :3]
        shoulder = body_keypoints(self.model, pose[None], root[None])[0, ARM_KEYPOINTS[side][0]]
        own = np.ones(len(residual), dtype=bool)
        for c, cm in enumerate(cams):
            lo, up, sh = cm.camera.project(np.vstack([axis, shoulder[None]])) - cm.origin
            n = np.array([-(up[1] - lo[1]), up[0] - lo[0]])
            sign = np.sign((sh - lo) @ n)
            px = residual[starts[c] : starts[c + 1]]
            if sign != 0.0:
                own[starts[c] : starts[c + 1]] = ((px - lo) @ n) * sign >= 0.0
        return own

    def _search_arm(self, cams, dt_stack, dt_size, residual, starts, pose, root, side, split=False):
        """Best distinct arm angles (k, 4) and their costs for one arm, the rest of ``pose`` held.  ``split``:
        instead of the other arm, the other half of each view is taken as explained (the first round, so that
        one arm does not claim both arms' foreground)."""
        d_other = np.empty(len(residual))
        if split:
            d_other[:] = np.where(self._own_side(cams, residual, starts, pose, root, side), np.inf, 0.0)
        else:
            joints, radii, _ = self._project(cams, pose[None], root[None], 1 - side)
            _k.other_arm_distance(residual, starts, joints, radii, d_other)
        idx = ARM_ANGLES[side]

        def evaluate(arms):
            poses = np.repeat(pose[None], len(arms), axis=0)
            poses[:, idx] = arms
            roots = np.repeat(root[None], len(arms), axis=0)
            cost, places = self._score(cams, dt_stack, dt_size, residual, starts, d_other, poses, roots, side)
            return cost, places

        # The hypothesis's own arm first: where nothing does better (an arm hidden by the torso in every view
        # costs nothing wherever it hangs), the stable sort keeps it.
        arms = np.concatenate([pose[None, idx], self.grid])
        cost, places = evaluate(arms)
        step = self.fine_step.copy()
        for _ in range(REFINE_LEVELS):
            seeds = self._distinct(np.argsort(cost, kind="stable"), places, REFINE_SEEDS)
            fine = np.concatenate([_local_grid(arms[i], step) for i in seeds])
            f_cost, f_places = evaluate(fine)
            arms = np.concatenate([arms[seeds], fine])
            cost = np.concatenate([cost[seeds], f_cost])
            places = np.concatenate([places[seeds], f_places])
            step = step / 2.0
        best = self._distinct(np.argsort(cost, kind="stable"), places, self.keep)
        return arms[best], cost[best]

    def propose(self, features, poses, roots) -> ArmProposals:
        """Arm proposals for each hypothesis (poses (M, 13) rad, roots (M, 3) m) against one frame's features.

        For each hypothesis: the left arm searched against the left half of each view, the right with the new
        left held, the left again with the new right.  Returns the hypothesis with both new arms, and each arm's
        runners-up with the other arm's best."""
        from mvpose.body.kinematics import forward_kinematics

        poses = np.atleast_2d(np.asarray(poses, np.float64))
        roots = np.atleast_2d(np.asarray(roots, np.float64))
        cams = self.cameras(features)
        h = max(cm.mask.shape[0] for cm in cams)
        w = max(cm.mask.shape[1] for cm in cams)
        dt_stack = np.full((len(cams), h, w), self.cap, np.float32)
        dt_size = np.empty((len(cams), 2), np.int64)
        for c, cm in enumerate(cams):
            hh, ww = cm.mask.shape
            dt_stack[c, :hh, :ww] = cm.outside_dt
            dt_size[c] = (ww, hh)
        transforms = forward_kinematics(self.model, poses, roots).part_transforms
        out_pose, out_root, out_parent, out_cost = [], [], [], []
        for m in range(len(poses)):
            residual, starts = self._residual(cams, transforms[m])
            current = poses[m].copy()
            found = [None, None]
            for k, side in enumerate((0, 1, 0)):
                arms, cost = self._search_arm(cams, dt_stack, dt_size, residual, starts, current, roots[m], side,
                                              split=k == 0)  # fmt: skip
                current[ARM_ANGLES[side]] = arms[0]
                found[side] = (arms, cost)
            out_pose.append(current.copy())
            out_cost.append(found[0][1][0])
            for side in (0, 1):
                arms, cost = found[side]
                for a, c in zip(arms[1:], cost[1:], strict=True):
                    p = current.copy()
                    p[ARM_ANGLES[side]] = a
                    out_pose.append(p)
                    out_cost.append(c)
            n_new = len(out_pose) - len(out_root)
            out_root.extend([roots[m]] * n_new)
            out_parent.extend([m] * n_new)
        return ArmProposals(np.asarray(out_pose).reshape(-1, 13), np.asarray(out_root).reshape(-1, 3),
                            np.asarray(out_parent, np.int64), np.asarray(out_cost, np.float64))  # fmt: skip
