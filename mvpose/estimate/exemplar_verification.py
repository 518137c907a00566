"""Pose verification using 2D shape exemplars across cameras (§3.6.1, eq. 8, Fig. 6).

Each candidate pose π (:class:`~mvpose.estimate.pose_selection.PoseCandidates`)
was proposed by one camera c at a root pixel.  Verification:

1. Back-project the root pixel into camera c's viewing ray and sample
   ``depth_samples`` 3D roots along it, ``±depth_range_m`` around the point of
   the ray nearest to the blob's approximate root.
2. Map π into every camera c' (c included) by the torso rotation only:
   ψt_rel' = wrap(ψt − azimuth(c', approx_root)) (see
   :mod:`mvpose.estimate.camera_relative`), re-discretised to the nearest grid
   pose (:meth:`PoseGrid.nearest`), whose exemplar is its leaf prototype
   (``tree.leaf_of_pose``, the library's look-up table).
3. Match that exemplar in c' at the projection of every sampled root that has
   foreground support (mask set at the root pixel), searching ± ``search_px``
   library pixels; the observation O_c' is the uni-directional chamfer
   distance (mean DT of c''s silhouette edges under the exemplar's contour
   points, library px, as O_L of §3.4.3).  The best location per camera is
   kept; a camera without foreground support gets ``EMPTY_CHAMFER_PX`` and no
   location.
4. Eq. 8: log p(π | O) = Σ_c log p(π | O_c), with ``log_likelihood(O)`` (a
   callable on the (M, C) array of O) or, by default, −O / ``sigma_px``
   (an exponential likelihood; the prior of eq. 6 is the same for all
   cameras of one pose and is left out).
5. The best per-camera root locations are triangulated
   (:func:`mvpose.cameras.triangulation.triangulate_points`, DLT + LM) into x.
   We triangulate in each camera's library-scale frame (``CameraFeatures.camera``,
   the full camera scaled by ``factor``: the same rays as full resolution), so
   ``max_reprojection_px`` is in library px, i.e. comparable to centimetres
   whatever the camera resolution.  A triangulation whose reprojection error
   in any used camera exceeds it (the paper: "distance between triangulated
   point pairs exceeds a threshold") or that has fewer than 2 views is
   inconsistent, and the pose is discarded.
6. Torso correction ψ_corr (Fig. 6).  :func:`torso_correction_angle` gives the
   paper's angle, from the camera's optical axis to the ray towards the root in
   the ground plane: ψ_corr = wrap(a_ray − a_axis) with a_ray the azimuth of
   the camera centre seen from the root and a_axis that of −(optical axis);
   positive (counter-clockwise seen from above) for a root left of the image
   centre.  In the paper's optical-axis convention the perspective world
   heading is ψt = ψt_rel + a_axis + ψ_corr.  This project's candidates are
   already converted with the ray azimuth at ``approx_root`` (= a_axis +
   ψ_corr(approx_root)), so the correction applied here, and returned as
   ``psi_corr``, is the change of that angle once the root is known:
   ψ_corr(c, x) − ψ_corr(c, approx_root), added to ψt.
7. Rank by eq. 8, NMS with eq. 7 on world keypoints of (π, x) at u_PosVerEx,
   keep K_PosVerEx.  Steps 5–6 run only for the candidates the NMS reaches
   (a prefix of the ranking that doubles until K_PosVerEx survive; about
   3 000 of 30 000 with the paper's K values): the same result as for all.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mvpose.body.kinematics import keypoints as body_keypoints
from mvpose.cameras.triangulation import triangulate_points
from mvpose.estimate import _verification_kernels as _k
from mvpose.estimate.camera_relative import _wrap, camera_azimuth, camera_relative_psi_t
from mvpose.estimate.padded_contours import PaddedContours
from mvpose.estimate.pose_selection import PoseCandidates, nms_pose_distance
from mvpose.thread_jobs import camera_chunks, run_jobs

#: O (library px) of a camera where no sampled root has foreground support.
EMPTY_CHAMFER_PX = 20.0
#: DT value (px) counted for an exemplar contour point outside the camera's ROI.
OUTSIDE_ROI_PX = 20.0


@dataclass(frozen=True, eq=False)
class VerifiedPoses:
    """Verified candidate 3D poses of one frame, best first (§3.6.1).

    pose : (M, 13) world joint angles (rad), ψt corrected by ``psi_corr``.
    root : (M, 3) triangulated torso centre x (world, m).
    score : (M,) log p(π | O) of eq. 8.
    per_camera_chamfer : (M, C) O_c (library px); ``EMPTY_CHAMFER_PX`` without foreground support.
    root_px : (M, C, 2) best root location per camera (full-resolution px; NaN where unsupported).
    consistent : (M,) triangulation consistent (always True unless ``keep_inconsistent``).
    psi_corr : (M,) correction added to ψt (rad), see the module docstring.
    candidate : (M,) row of the input :class:`PoseCandidates`.
    """

    pose: np.ndarray
    root: np.ndarray
    score: np.ndarray
    per_camera_chamfer: np.ndarray
    root_px: np.ndarray
    consistent: np.ndarray
    psi_corr: np.ndarray
    candidate: np.ndarray

    def __len__(self) -> int:
        return int(self.score.size)

    def take(self, idx: np.ndarray) -> VerifiedPoses:
        """The rows ``idx`` (in that order)."""
        i = np.asarray(idx, dtype=np.int64)
        return VerifiedPoses(*(getattr(self, f)[i] for f in self.__dataclass_fields__))


def optical_axis_azimuth(camera) -> float:
    """Ground-plane azimuth (rad) of −(optical axis): the direction towards the camera of a point ahead of it."""
    z = np.asarray(camera.R, dtype=np.float64)[2]
    if math.hypot(z[0], z[1]) < 1e-9:
        raise ValueError(f"camera {getattr(camera, 'name', '?')!r} looks straight up or down: no axis azimuth")
    return math.atan2(-z[1], -z[0])


def torso_correction_angle(camera, root) -> np.ndarray:
    """(N,) ψ_corr of Fig. 6 (rad): wrap(azimuth of the ray root → camera − :func:`optical_axis_azimuth`).

    Positive for roots left of the image centre (the ray turns counter-clockwise
    from the axis seen from above); zero on the optical axis.
    """
    return _wrap(camera_azimuth(camera, root) - optical_axis_azimuth(camera))


def _depth_samples(camera, root_lib_px: np.ndarray, approx_root: np.ndarray, n: int, half_range: float):
    """(K, S, 3) points along the rays of library-scale pixels ``root_lib_px`` (K, 2) around ``approx_root``."""
    origin, d = camera.pixel_rays(root_lib_px)
    t0 = np.maximum(np.einsum("ki,ki->k", approx_root[None, :] - origin, d), 0.05)
    steps = np.linspace(-half_range, half_range, n) if n > 1 else np.zeros(1)
    t = np.maximum(t0[:, None] + steps[None, :], 0.05)
    return origin[:, None, :] + t[..., None] * d[:, None, :]


def _unique_rows(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct rows of ``key`` (K, D) in lexicographic order and each row's index among them: what
    ``np.unique(key, axis=0, return_inverse=True)`` returns, 7x faster (4 against 31 ms for 30 000 rows:
    that sorts the rows as opaque records, this by a lexsort of the columns)."""
    order = np.lexsort(key.T[::-1])
    ordered = key[order]
    first = np.empty(len(key), dtype=bool)
    first[:1] = True
    np.any(ordered[1:] != ordered[:-1], axis=1, out=first[1:])
    inverse = np.empty(len(key), dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    return ordered[first], inverse


def verify_by_exemplars(
    candidates: PoseCandidates,
    features: Sequence,
    *,
    grid,
    tree,
    model,
    approx_root,
    config,
    exemplar_size: tuple[int, int],
    depth_samples: int = 11,
    depth_range_m: float = 0.5,
    search_px: int = 2,
    sigma_px: float = 1.0,
    log_likelihood: Callable[[np.ndarray], np.ndarray] | None = None,
    max_reprojection_px: float = 3.0,
    keep_inconsistent: bool = False,
    n_threads: int = 1,
    contours: PaddedContours | None = None,
) -> VerifiedPoses:
    """Verify candidate poses with the other cameras' 2D exemplars (§3.6.1); see the module docstring.

    ``features`` : per camera :class:`~mvpose.preprocess.CameraFeatures` (mask,
    dt, roi, factor, camera at library scale, to_full), indexed like
    ``candidates.camera``; ``approx_root`` (3,) m: the blob's upper-body centre;
    ``config`` : :class:`~mvpose.estimate.estimate_config.CascadeConfig`
    (u_pos_ver_ex_cm, k_pos_ver_ex); ``exemplar_size`` (w, h) px of the library
    exemplars (the root is at ((w-1)/2, (h-1)/2)); ``n_threads`` : cameras
    searched in parallel (results do not depend on it); ``contours`` : the tree's
    contour points relative to the exemplar anchor as
    :class:`~mvpose.estimate.padded_contours.PaddedContours` (the matcher's
    ``contours``; built from ``tree`` when not given).
    """
    feats = list(features)
    n_cam = len(feats)
    if n_cam == 0:
        raise ValueError("features must hold one CameraFeatures per camera, got none")
    root0 = np.asarray(approx_root, dtype=np.float64).reshape(-1)
    if root0.shape != (3,) or not np.isfinite(root0).all():
        raise ValueError(f"approx_root must be a finite (3,) world point in metres, got {np.shape(approx_root)}")
    if int(depth_samples) < 1 or not depth_range_m >= 0.0 or int(search_px) < 0 or not sigma_px > 0.0:
        raise ValueError(
            "depth_samples must be >= 1, depth_range_m >= 0, search_px >= 0 and sigma_px > 0; got "
            f"{depth_samples}, {depth_range_m}, {search_px}, {sigma_px}"
        )
    cam_of = np.asarray(candidates.camera, dtype=np.int64)
    if cam_of.size and (cam_of.min() < 0 or cam_of.max() >= n_cam):
        raise ValueError(f"candidates.camera holds camera indices outside 0..{n_cam - 1} (one features entry each)")
    k = len(candidates)
    if k == 0:
        return _empty(n_cam)
    pose = np.ascontiguousarray(candidates.pose, dtype=np.float64)
    pose_id = np.asarray(candidates.pose_id, dtype=np.int64)
    w, h = (int(s) for s in exemplar_size)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    anchor = np.array([math.floor(cx), math.floor(cy)])
    frac = np.array([cx, cy]) - anchor
    if contours is None:
        contours = PaddedContours.from_tree(tree, (w, h))
    leaf_of_pose = np.asarray(tree.leaf_of_pose)

    # (1) Sampled 3D roots along each candidate's ray (library-scale camera of the proposing camera).  The
    # candidates proposed at one pixel of one camera share them (some 500 distinct of 30 000 per frame): each
    # distinct (camera, pixel) is sampled and projected once, row by row as for every candidate.
    key = np.concatenate([cam_of[:, None].astype(np.float64), np.asarray(candidates.root_px, np.float64)], axis=1)
    ukey, urow = _unique_rows(key)
    ucam = ukey[:, 0].astype(np.int64)
    samples = np.empty((ukey.shape[0], int(depth_samples), 3))
    for c in np.unique(ucam):
        sel = ucam == c
        f = feats[int(c)]
        lib_px = f.from_full(ukey[sel, 1:])
        samples[sel] = _depth_samples(f.camera, lib_px, root0, int(depth_samples), float(depth_range_m))
    flat = samples.reshape(-1, 3)

    obs = np.full((k, n_cam), EMPTY_CHAMFER_PX)
    loc = np.full((k, n_cam, 2), np.nan)  # library-scale pixels of each camera's scaled camera

    # (2) The pose as each camera sees it → nearest grid pose → its leaf exemplar.  Only ψt differs between
    # the cameras, and from the candidate's own grid pose (which gives the head and arms): the rest of the
    # nearest pose is found once for all cameras.
    psi_rel = np.stack([camera_relative_psi_t(pose[:, 2], root0, f.camera) for f in feats], axis=1)
    nodes = leaf_of_pose[grid.nearest_turned(pose, psi_rel, hint=pose_id)]

    def prepare(c: int):
        f = feats[c]
        node = np.ascontiguousarray(nodes[:, c], dtype=np.int64)
        # (3) Local chamfer search at the projections of the sampled roots.
        uv = np.asarray(f.camera.project(flat)).reshape(samples.shape[0], -1, 2)
        ahead = (np.asarray(f.camera.depth(flat)) > 0.05).reshape(samples.shape[0], -1)
        ax = np.ascontiguousarray(np.where(ahead, uv[..., 0] - f.roi[0] - frac[0], -1e9)[urow])
        ay = np.ascontiguousarray(np.where(ahead, uv[..., 1] - f.roi[1] - frac[1], -1e9)[urow])
        dt = np.ascontiguousarray(f.dt, dtype=np.float32)
        padded, stride, lin = contours.padded(dt, OUTSIDE_ROI_PX)
        # Candidates of one exemplar together: the kernel reuses the sums at their common locations.
        order = np.argsort(node, kind="stable")
        return node, ax, ay, dt, np.ascontiguousarray(f.mask, dtype=np.uint8), padded, stride, lin, order

    prepared = run_jobs(prepare, [(c,) for c in range(n_cam)], n_threads)
    found = [(np.empty(k), np.empty(k, np.int64), np.empty(k, np.int64)) for _ in range(n_cam)]

    def search(c: int, a: int, b: int) -> None:
        node, ax, ay, dt, mask, padded, stride, lin, order = prepared[c]
        best, bx, by = found[c]
        _k.best_chamfer_locations(
            dt, mask, padded, contours.pad, stride, lin, contours.box, contours.points, contours.offsets,
            node, ax, ay, int(search_px), OUTSIDE_ROI_PX, order[a:b], best, bx, by,
        )  # fmt: skip

    # (camera, chunk of candidates) jobs (the kernel releases the GIL): 3 cameras keep 2 threads busy.
    run_jobs(search, camera_chunks([k] * n_cam, 4 * n_threads), n_threads)
    for c, (best, bx, by) in enumerate(found):
        f = feats[c]
        ok = np.isfinite(best)
        obs[ok, c] = best[ok]
        loc[ok, c, 0] = bx[ok] + frac[0] + f.roi[0]
        loc[ok, c, 1] = by[ok] + frac[1] + f.roi[1]

    # (4) Eq. 8.
    if log_likelihood is None:
        logp = -obs / float(sigma_px)
    else:
        logp = np.asarray(log_likelihood(obs), dtype=np.float64)
        if logp.shape != obs.shape:
            raise ValueError(f"log_likelihood must map O {obs.shape} to an array of the same shape, got {logp.shape}")
    score = logp.sum(axis=1)

    # (5)-(7) in rank order.  Only the candidates that eq. 7's greedy NMS reaches before K_PosVerEx are kept
    # need x, ψ_corr and keypoints: a prefix of the ranking is triangulated and suppressed, and the prefix
    # doubles until K_PosVerEx survive or it holds every candidate.  Greedy NMS decides a prefix's
    # candidates as it decides them in the whole list, so the result is that of the whole list.
    order = np.argsort(-score, kind="stable")
    k_keep = int(config.k_pos_ver_ex)
    cams = [f.camera for f in feats]
    consistent = np.zeros(k, dtype=bool)
    root = np.full((k, 3), np.nan)
    psi_corr = np.zeros(k)
    out_pose = pose.copy()
    kp = None
    size = min(k, max(2 * k_keep, _FIRST_PREFIX))
    done = 0
    while True:
        new = order[done:size]
        _place(new, loc, cams, cam_of, root0, float(max_reprojection_px), consistent, root, psi_corr, pose, out_pose)
        r = np.where(np.isfinite(root[new]), root[new], root0[None])
        kp_new = body_keypoints(model, out_pose[new], r)
        if kp is None:
            kp = np.empty((k, *kp_new.shape[1:]))
        kp[new] = kp_new
        ranked = order[:size] if keep_inconsistent else order[:size][consistent[order[:size]]]
        keep = nms_pose_distance(kp[ranked], float(config.u_pos_ver_ex_cm), k_keep) if ranked.size else ranked
        if keep.size >= k_keep or size >= k:
            break
        done, size = size, min(k, 2 * size)
    if keep.size == 0:
        return _empty(n_cam)
    idx = ranked[keep]
    full_px = np.full((idx.size, n_cam, 2), np.nan)
    for c, f in enumerate(feats):
        full_px[:, c] = f.to_full(loc[idx, c] - np.asarray(f.roi[:2], dtype=np.float64))
    return VerifiedPoses(
        out_pose[idx], root[idx], score[idx], obs[idx], full_px, consistent[idx], psi_corr[idx], idx.astype(np.int64)
    )


#: Candidates triangulated first, in rank order (at least 2 K_PosVerEx): most frames need one round.  On
#: platform-12 (fast preset) ~93 % of a prefix triangulate consistently and eq. 7 at u_PosVerEx suppresses
#: few, so the K_PosVerEx-th kept candidate lies at rank 101-107 of the consistent ones: 2 K_PosVerEx
#: suffices, and a larger floor only triangulates candidates that are never kept.
_FIRST_PREFIX = 128


def _place(idx, loc, cameras, cam_of, root0, max_reprojection_px, consistent, root, psi_corr, pose, out_pose) -> None:
    """Steps (5)-(6) for the candidates ``idx``: triangulated x (NaN when inconsistent), ψ_corr, the corrected pose."""
    sub = loc[idx]
    valid = np.isfinite(sub[..., 0])
    tri = triangulate_points(cameras, np.where(valid[..., None], sub, 0.0), valid, threshold_px=max_reprojection_px)
    ok = tri.ok & tri.consistent & (tri.n_views >= 2)
    consistent[idx] = ok
    root[idx] = np.where(ok[:, None], tri.points, np.nan)
    # Torso correction: the ray azimuth of the proposing camera at x instead of at approx_root.
    corr = np.zeros(idx.size)
    cam_sub = cam_of[idx]
    for c in np.unique(cam_sub):
        sel = (cam_sub == c) & ok
        if sel.any():
            cam = cameras[int(c)]
            corr[sel] = _wrap(camera_azimuth(cam, root[idx[sel]]) - camera_azimuth(cam, root0[None])[0])
    psi_corr[idx] = corr
    out_pose[idx, 2] = _wrap(pose[idx, 2] + corr)


def _empty(n_cam: int) -> VerifiedPoses:
    z = np.zeros(0)
    return VerifiedPoses(
        np.zeros((0, 13)), np.zeros((0, 3)), z, np.zeros((0, n_cam)), np.zeros((0, n_cam, 2)),
        np.zeros(0, bool), z, np.zeros(0, np.int64),
    )  # fmt: skip
