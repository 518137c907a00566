"""2D keypoint detections as an optional cue of the cascade (beside eq. 9 and the hypotheses of §3.4–3.6).

Users often have per-camera 2D detections of their footage (OpenPose, RTMPose,
MediaPipe: :mod:`mvpose.keypoints2d`).  Silhouettes cannot tell a person's
front from their back when the cameras stand in front of and behind them (a
front/back flip with the arms swapped casts nearly the same silhouettes), and
they say little about a hand in front of the body; detections say both, but
swap left and right now and then, miss joints and jitter.  This module turns
them into

* a log-likelihood term added to eq. 9's score in rendering verification
  (:meth:`KeypointCue.log_likelihood`): per camera c with detections, the
  model's keypoints B_j (eq. 7: head centre, shoulders, elbows, wrists) are
  projected (distortion included) and compared with the detected joints d_j by
  a robust, confidence-weighted cost

      E_c = Σ_j c_j ρ(|P_c(B_j) − d_j| / s_c),    ρ(r) = r² / (1 + r²)   (Geman–McClure),

  with s_c = f_c σ / depth_c(x) the image size of ``sigma_m`` metres at the
  root.  ρ is bounded by 1, so one wrong joint costs at most its confidence.  A
  detector's left/right swap in one view is handled explicitly: each camera
  takes the cheaper of its detections as labelled and with left and right
  exchanged plus ``swap_penalty``, so a swapped view neither drags the arms nor
  outvotes the views that agree;  the term is log p_K = −weight Σ_c E_c.
* hypotheses (:meth:`KeypointCue.hypotheses`): the detected joints triangulated
  (DLT + LM, :func:`mvpose.cameras.triangulation.triangulate_points`, the views
  whose reprojection error exceeds a threshold dropped) and turned into poses by
  the inverse kinematics of §3.7 (:func:`mvpose.temporal.inverse_kinematics.inverse_kinematics`),
  started from the heading the shoulder line and the labels give and from its
  reverse; they join the exemplar-verified detections before rendering verification.

The head centre of a detection is the midpoint of the ears when both are found
(they sit beside the head's centre), else it is left out.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mvpose.body.kinematics import keypoints as body_keypoints
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.cameras.triangulation import triangulate_points
from mvpose.estimate.estimate_config import KeypointsConfig
from mvpose.keypoints2d.openpose_json import Keypoints2D, map_joints, pick_subject
from mvpose.keypoints2d.skeletons import JOINTS

#: The keypoints of eq. 7 the detections give, as indices into the 8 keypoints B (torso centre excluded).
CUE_KEYPOINTS = (1, 2, 3, 4, 5, 6, 7)
#: Each cue keypoint's left/right counterpart (positions within :data:`CUE_KEYPOINTS`).
_SWAP = np.array([0, 4, 5, 6, 1, 2, 3])
_J = {name: i for i, name in enumerate(JOINTS)}
_ARMS = ("l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist")


#: The settings of the cue: the ``[keypoints]`` section of an estimate configuration.
KeypointCueSettings = KeypointsConfig


def _head_from_ears(joints: np.ndarray, min_confidence: float) -> np.ndarray:
    """(..., 3) head centre (x, y, c) from the ears of ``joints`` (..., len(JOINTS), 3)."""
    le, re = joints[..., _J["l_ear"], :], joints[..., _J["r_ear"], :]
    ok = (le[..., 2] >= min_confidence) & (re[..., 2] >= min_confidence)
    out = np.full((*joints.shape[:-2], 3), np.nan)
    out[..., :2] = np.where(ok[..., None], 0.5 * (le[..., :2] + re[..., :2]), np.nan)
    out[..., 2] = np.where(ok, np.minimum(le[..., 2], re[..., 2]), 0.0)
    return out


class KeypointCue:
    """Per-camera 2D detections of a sequence, matched to its cameras, as a cue of the cascade (module docstring).

    ``detections`` : a read folder (:func:`mvpose.keypoints2d.openpose_json.read_keypoints2d`); ``cameras`` : the
    sequence's full-resolution cameras (decoded sizes: the detections' pixels); ``frames`` : the sequence's frame
    numbers.  The subject's person is picked per camera by tracking from the largest.  Cameras without a
    detections folder, and frames without a file, simply give nothing.
    """

    def __init__(self, detections: Keypoints2D, cameras: Sequence[PinholeCamera], settings: KeypointCueSettings):
        self.settings = settings
        self.cameras = list(cameras)
        matched, _ = detections.match_cameras([c.name for c in self.cameras])
        self._frame_pos = {int(f): i for i, f in enumerate(detections.frames)}
        n_frames = len(detections.frames)
        # (C, F, 7, 3): x, y (px), confidence, 0 where missing or below min_confidence.
        obs = np.full((len(self.cameras), n_frames, len(CUE_KEYPOINTS), 3), np.nan)
        obs[..., 2] = 0.0
        for c, cam in enumerate(self.cameras):
            det = matched.get(cam.name)
            if det is None:
                continue
            picked = pick_subject(det, detections.skeleton, method="track").keypoints
            joints = map_joints(picked, detections.skeleton)
            obs[c, :, 0] = _head_from_ears(joints, settings.min_confidence)
            for k, name in enumerate(_ARMS):
                obs[c, :, 1 + k] = joints[:, _J[name]]
        low = ~(obs[..., 2] >= settings.min_confidence)
        obs[low] = np.array([np.nan, np.nan, 0.0])
        frames = np.asarray(detections.frames, dtype=np.int64)
        #: (C, F) bool: the frames whose left/right labels were exchanged to follow the camera's earlier frames.
        self.relabelled = np.zeros(obs.shape[:2], dtype=bool)
        for c in range(len(self.cameras)):
            self.relabelled[c] = relabel_swaps(obs[c], frames, settings.swap_margin)
        self.observations = obs
        self.n_cameras_with_detections = int(sum(cam.name in matched for cam in self.cameras))

    def frame(self, frame: int) -> np.ndarray | None:
        """(C, 7, 3) detections of ``frame`` (x, y px, confidence) in sequence camera order, None without any."""
        i = self._frame_pos.get(int(frame))
        if i is None:
            return None
        obs = self.observations[:, i]
        return obs if (obs[..., 2] > 0).any() else None

    # -- the likelihood term ---------------------------------------------------------------------
    def log_likelihood(self, model, obs: np.ndarray, poses: np.ndarray, roots: np.ndarray) -> np.ndarray:
        """(N,) log p_K of poses (N, 13) rad / roots (N, 3) m against one frame's detections ``obs`` (C, 7, 3)."""
        kp = body_keypoints(model, poses, roots)[:, CUE_KEYPOINTS]
        return -self.settings.weight * self.camera_costs(kp, roots, obs).sum(axis=1)

    def camera_costs(self, kp: np.ndarray, roots: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """(N, C) E_c of cue keypoints ``kp`` (N, 7, 3) m: the cheaper of labelled and swapped (+ swap_penalty)."""
        return self._costs(kp, roots, obs)[0]

    def _costs(self, kp: np.ndarray, roots: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, C) E_c and (N, C) bool: camera c read with left and right exchanged."""
        s = self.settings
        n = kp.shape[0]
        out = np.zeros((n, len(self.cameras)))
        swap = np.zeros((n, len(self.cameras)), dtype=bool)
        for c, cam in enumerate(self.cameras):
            conf = obs[c, :, 2]
            if not (conf > 0).any():
                continue
            uv = np.asarray(cam.project(kp.reshape(-1, 3))).reshape(n, -1, 2)
            depth = np.maximum(np.asarray(cam.depth(roots)).reshape(n), 0.1)
            scale = (0.5 * (cam.fx + cam.fy) * s.sigma_m / depth)[:, None]
            det = np.where(conf[:, None] > 0, obs[c, :, :2], 0.0)
            labelled = _robust_cost(uv, det, conf, scale)
            swapped = _robust_cost(uv, det[_SWAP], conf[_SWAP], scale) + s.swap_penalty
            out[:, c] = np.minimum(labelled, swapped)
            swap[:, c] = swapped < labelled
        return out, swap

    def optimisation_targets(self, model, obs: np.ndarray, poses, roots, cameras, full_index) -> tuple:
        """The term of :meth:`log_likelihood` for the local optimisation (§3.6.3), per hypothesis.

        ``cameras`` : the optimisation's cameras (the features' cameras), ``full_index`` : each one's index into
        the sequence cameras.  Each camera keeps the labelling (as detected or exchanged) that fits the start pose
        best; the detections move into that camera's undistorted pixels (same rays), the scale s_c is taken at
        the start root, and the weights put −weight Σ E_c on D_C's footing (log p_S ≈ −Σ_c O_c / 2 px, so
        2 · weight / C per camera).  Returns (K, C, 8, 2) targets, (K, C, 8) weights, (K, C) scales.
        """
        from mvpose.cameras.upright_view import transfer_pixels

        s = self.settings
        p = np.asarray(poses, np.float64).reshape(-1, 13)
        r = np.asarray(roots, np.float64).reshape(-1, 3)
        kp = body_keypoints(model, p, r)[:, CUE_KEYPOINTS]
        _, swap = self._costs(kp, r, obs)
        n, n_cam = len(p), len(cameras)
        target = np.zeros((n, n_cam, 8, 2))
        weight = np.zeros((n, n_cam, 8))
        scale = np.ones((n, n_cam))
        factor = 2.0 * s.weight / max(n_cam, 1)
        for c, (cam, full) in enumerate(zip(cameras, full_index, strict=True)):
            det = obs[full]
            conf = det[:, 2]
            if not (conf > 0).any():
                continue
            px = transfer_pixels(self.cameras[full], cam, np.where(conf[:, None] > 0, det[:, :2], 0.0))
            xy = cam.undistort_pixels(px)
            und = np.column_stack([cam.fx * xy[:, 0] + cam.cx, cam.fy * xy[:, 1] + cam.cy])
            depth = np.maximum(np.asarray(cam.depth(r)).reshape(n), 0.1)
            scale[:, c] = 0.5 * (cam.fx + cam.fy) * s.sigma_m / depth
            for i in range(n):
                order = _SWAP if swap[i, c] else np.arange(len(CUE_KEYPOINTS))
                target[i, c, 1:] = und[order]
                weight[i, c, 1:] = factor * conf[order]
        return target, weight, scale

    # -- hypotheses --------------------------------------------------------------------------------
    def triangulate(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Triangulated cue keypoints of one frame: (7, 3) m (NaN where fewer than 2 consistent views) and the
        views used (7,)."""
        s = self.settings
        px = np.transpose(obs[..., :2], (1, 0, 2))  # (7, C, 2)
        valid = np.transpose(obs[..., 2] > 0, (1, 0)).copy()
        points = np.full((len(CUE_KEYPOINTS), 3), np.nan)
        views = np.zeros(len(CUE_KEYPOINTS), np.int64)
        for _ in range(len(self.cameras)):
            todo = valid.sum(axis=1) >= 2
            if not todo.any():
                break
            tri = triangulate_points(self.cameras, np.where(valid[..., None], px, 0.0), valid, threshold_px=1e9)
            err = np.where(valid, tri.reprojection_errors, -1.0)
            worst = np.argmax(err, axis=1)
            bad = todo & (err[np.arange(len(err)), worst] > s.triangulation_px) & (valid.sum(axis=1) > 2)
            good = todo & tri.ok & (err.max(axis=1) <= s.triangulation_px)
            points[good] = tri.points[good]
            views[good] = valid[good].sum(axis=1)
            if not bad.any():
                break
            valid[np.flatnonzero(bad), worst[bad]] = False
            valid[good] = False  # done
        return points, views

    def hypotheses(self, model, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Poses (M, 13) rad and roots (M, 3) m fitted to the triangulated detections ``obs`` (C, 7, 3) of one
        frame (M = 0, or 2: from the heading the labelled shoulders give and from its reverse), by the inverse
        kinematics of §3.7 started upright with the arms down, the root below the shoulders' midpoint."""
        from mvpose.temporal.inverse_kinematics import inverse_kinematics

        points, _ = self.triangulate(obs)
        ls, rs = points[1], points[4]
        if not (np.isfinite(ls).all() and np.isfinite(rs).all()):
            return np.zeros((0, 13)), np.zeros((0, 3))
        across = ls - rs  # the subject's right -> left
        forward = np.array([across[1], -across[0]])  # facing = left x up
        if np.hypot(*forward) < 1e-6:
            return np.zeros((0, 13)), np.zeros((0, 3))
        heading = float(np.arctan2(forward[1], forward[0]))
        targets = np.zeros((8, 3))
        weights = np.zeros(8)
        for k, b in enumerate(CUE_KEYPOINTS):
            if np.isfinite(points[k]).all():
                targets[b] = points[k]
                weights[b] = 1.0
        neutral = _neutral_pose(model)
        starts = []
        for h in (heading, heading + np.pi):
            p = neutral.copy()
            p[2] = h + _heading_offset(model)
            starts.append(p)
        mid = 0.5 * (ls + rs)
        root = mid - np.array([0.0, 0.0, _shoulder_height(model)])
        init_root = np.repeat(root[None], 2, axis=0)
        res = inverse_kinematics(
            model, np.repeat(targets[None], 2, axis=0), np.array(starts), init_root, weights=weights, max_iterations=40
        )
        pose = np.asarray(res.pose, np.float64).reshape(-1, 13).copy()
        pose[:, 2] = (pose[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
        return pose, np.asarray(res.root, np.float64).reshape(-1, 3)


def relabel_swaps(obs: np.ndarray, frames: np.ndarray, margin: float, max_gap: int = 3) -> np.ndarray:
    """Undo a detector's left/right swaps in one camera by following its own earlier frames, in place.

    ``obs`` (F, 7, 3): the camera's cue keypoints per frame (head, left arm, right arm; x, y, confidence 0 where
    missing); ``frames`` (F,) their frame numbers.  Between consecutive frames (at most ``max_gap`` apart) the
    arm joints barely move, while the left and right arms lie a shoulder width apart: when a frame's
    detections fit the last kept frame's exchanged much better (mean distance of the joints found in both
    below ``margin`` times that as labelled), the detector has swapped, and the frame is relabelled.  A run of
    swapped frames is so relabelled as a whole, since each of its frames is compared with the one before it.
    Returns (F,) bool, the frames relabelled.  A camera that starts swapped stays so; the per-frame reading of
    :meth:`KeypointCue.camera_costs` handles that.
    """
    out = np.zeros(obs.shape[0], dtype=bool)
    prev = None
    prev_frame = None
    arms = np.arange(1, 7)
    for i in range(obs.shape[0]):
        cur = obs[i]
        found = cur[arms, 2] > 0
        if found.sum() < 2:
            continue
        if prev is not None and int(frames[i]) - int(prev_frame) <= max_gap:
            both = found & (prev[arms, 2] > 0)
            both_swapped = found[_SWAP[arms] - 1] & (prev[arms, 2] > 0)
            if both.sum() >= 2 and both_swapped.sum() >= 2:
                same = np.linalg.norm(cur[arms, :2] - prev[arms, :2], axis=1)[both].mean()
                swapped = cur[_SWAP[arms]]
                cross = np.linalg.norm(swapped[:, :2] - prev[arms, :2], axis=1)[both_swapped].mean()
                if cross < margin * same:
                    obs[i] = cur[_SWAP]
                    out[i] = True
        prev = obs[i].copy()
        prev_frame = frames[i]
    return out


def _robust_cost(uv: np.ndarray, det: np.ndarray, conf: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(N,) Σ_j conf_j ρ(|uv_j − det_j| / scale) over the joints with conf > 0; uv (N, J, 2), det (J, 2)."""
    r2 = ((uv - det[None]) ** 2).sum(axis=2) / (scale * scale)
    return ((r2 / (1.0 + r2)) * conf[None]).sum(axis=1)


def _neutral_pose(model) -> np.ndarray:
    """The start of the inverse kinematics: upright torso (φt = θt = 90°), facing +x, head straight, arms down."""
    p = np.zeros(13)
    p[0] = p[1] = np.pi / 2
    return p


def _heading_offset(model) -> float:
    """ψt minus the facing azimuth of the generic body (the facing is perpendicular to its shoulder line)."""
    p = _neutral_pose(model)
    kp = body_keypoints(model, p[None], np.zeros((1, 3)))[0]
    across = kp[2] - kp[5]
    return -float(np.arctan2(-across[0], across[1]))


def _shoulder_height(model) -> float:
    p = _neutral_pose(model)
    kp = body_keypoints(model, p[None], np.zeros((1, 3)))[0]
    return float(0.5 * (kp[2, 2] + kp[5, 2]))


def load_keypoint_cue(folder, cameras: Sequence[PinholeCamera], settings: KeypointCueSettings) -> KeypointCue:
    """The cue of the detections folder ``folder`` (OpenPose JSON layout) for ``cameras``; errors name the folder."""
    from mvpose.keypoints2d.openpose_json import read_keypoints2d

    return KeypointCue(read_keypoints2d(folder), cameras, settings)


__all__ = ["CUE_KEYPOINTS", "KeypointCue", "KeypointCueSettings", "load_keypoint_cue"]
