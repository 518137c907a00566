"""3D candidate pose selection (§3.5): matched leaf exemplars → ranked, de-duplicated 3D poses.

For every leaf exemplar matched in any camera (§3.4.3) the observation O is
the bi-directional chamfer distance between the exemplar at its location and
the image's foreground edges (the mean of both directions); the posterior of
eq. 6 is shared by all poses Π_s of the exemplar, so matches are ranked by
it and expanded into their poses in that order, over all cameras.  The poses
are camera-relative (ψt relative to the camera); they are turned into world
poses with the camera's azimuth seen from an approximate root (the 3D blob).
Non-maximum suppression with the pose distance of eq. 7 (root-aligned, so
only the articulation and the torso heading count) at u_PosSel keeps the
K_PosSel best.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from mvpose.body.body_model import KEYPOINT_NAMES
from mvpose.body.kinematics import keypoints as body_keypoints
from mvpose.estimate import _selection_kernels as _k
from mvpose.estimate.camera_relative import world_pose_from_relative
from mvpose.estimate.hierarchical_matching import top_k_indices
from mvpose.thread_jobs import chunk_bounds, run_jobs

#: Distance (px) given to an exemplar whose window holds no image edge point.
EMPTY_WINDOW_PENALTY_PX = 20.0


@dataclass(frozen=True)
class PoseCandidates:
    """Candidate 3D poses of one frame, best first.

    pose : (N, 13) world joint angles (rad; ψt in the world frame).
    pose_id : (N,) grid pose id (camera-relative, as in the library).
    camera : (N,) index of the camera whose match proposed the pose.
    root_px : (N, 2) root location in that camera, full-resolution pixels.
    leaf : (N,) leaf node of the matched exemplar.
    chamfer : (N,) bi-directional chamfer distance O (px at library scale).
    score : (N,) log p(π | O) of eq. 6 (or −O when no PDFs are trained).
    """

    pose: np.ndarray
    pose_id: np.ndarray
    camera: np.ndarray
    root_px: np.ndarray
    leaf: np.ndarray
    chamfer: np.ndarray
    score: np.ndarray

    def __len__(self) -> int:
        return int(self.pose_id.size)


class LeafDistanceTransforms:
    """Distance transforms of leaf exemplars: the library's stored ones, or rendered on demand and cached.

    With ``stored`` (the library's ``leaf_dts`` section, built with ``[build] store_leaf_dts``) a leaf's
    DT is its row of the memory-mapped array.  Otherwise leaves are rendered when first needed and kept
    in an LRU cache across frames; the DTs are the same (the same kernel rendered both).

    The cache holds as many DTs as fit in ``max_bytes`` (default 1 GiB: about 29 000 leaves of 96×96
    float32), at least 256 (or exactly ``capacity``).  Consecutive frames match mostly the same leaves,
    so a cache that holds a frame's leaves avoids re-rendering them (real trial, 14 777 leaves:
    selection 0.66 → 0.23 s per frame against 4 096 slots).
    """

    def __init__(
        self,
        renderer,
        grid,
        tree,
        max_bytes: int = 1 << 30,
        capacity: int | None = None,
        n_threads: int = 1,
        stored: np.ndarray | None = None,
    ):
        self.renderer = renderer
        #: The library's DTs of every leaf ((n_leaves, h, w), :mod:`mvpose.library.leaf_distance_transforms`),
        #: memory-mapped; with them nothing is rendered or cached.
        self.stored = stored
        self._leaf0 = int(tree.level_offsets[-2])
        #: Threads that render the missing leaves (in chunks; the same DTs for any value).
        self.n_threads = int(n_threads)
        self.grid = grid
        self.tree = tree
        if capacity is None:
            w, h = (int(s) for s in renderer.image_size)
            capacity = max(256, int(max_bytes) // max(1, w * h * np.dtype(renderer.dt_dtype).itemsize))
        self.capacity = int(capacity)
        self._slot_of: OrderedDict[int, int] = OrderedDict()  # leaf -> slab row, least recently used first
        self._free: list[int] = []
        self._slab = np.zeros((0, 1, 1), np.float32)
        self._used = 0
        # Stored DTs are in the renderer's units from the start; rendered ones set it with the first leaf.
        self.dt_scale = float(renderer.dt_scale) if stored is not None else 1.0

    def stack(self, leaves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(DTs (U', h, w), slot (K,)) for the leaf nodes ``leaves`` (K,): ``DTs[slot[k]]`` is leaf k's DT.

        The DTs live in one slab that the cache reuses across calls (no copy per call); a leaf's slot
        stays valid until a later call evicts it.
        """
        leaves = np.asarray(leaves, dtype=np.int64)
        if self.stored is not None:
            return self.stored, leaves - self._leaf0
        uniq, inv = np.unique(leaves, return_inverse=True)
        slot_of = self._slot_of
        for u in uniq.tolist():
            if u in slot_of:
                slot_of.move_to_end(u)
        missing = [u for u in uniq.tolist() if u not in slot_of]
        if missing:
            # Evict least recently used leaves (never the ones of this call) to make room.
            wanted = set(uniq.tolist())
            limit = max(self.capacity, uniq.size)
            while slot_of and len(slot_of) + len(missing) > limit:
                old = next(iter(slot_of))
                if old in wanted:
                    break
                self._free.append(slot_of.pop(old))
            poses = self.grid.poses(self.tree.prototype[np.asarray(missing)])
            w, h = (int(s) for s in self.renderer.image_size)
            new_slots = np.array([self._take_slot((h, w), self.renderer.dt_dtype) for _ in missing], np.int64)
            slab = self._slab

            def render(a: int, b: int) -> None:
                # Straight into the slab: no list of chunks to concatenate and copy again under the GIL.
                slab[new_slots[a:b]] = self.renderer.distance_transforms(poses[a:b])

            # The exemplar kernel releases the GIL: chunks of at least 32 leaves side by side.
            chunks = chunk_bounds(len(poses), min(self.n_threads, max(1, len(poses) // 32)))
            run_jobs(render, chunks, self.n_threads)
            self.dt_scale = float(self.renderer.dt_scale)
            for leaf, slot in zip(missing, new_slots.tolist(), strict=True):
                slot_of[leaf] = slot
        slots = np.fromiter((slot_of[u] for u in uniq.tolist()), np.int64, uniq.size)
        return self._slab, slots[inv]

    def _take_slot(self, shape: tuple[int, int], dtype) -> int:
        if self._free:
            return self._free.pop()
        n = self._used
        if n >= self._slab.shape[0]:
            # The whole capacity at once: np.empty only reserves the memory, and a page is committed when a
            # DT is first written to it.  Growing by doubling instead copied the slab (8 192 -> 16 384 slots:
            # 0.3 s in one frame).  Only a call that needs more leaves than the capacity grows it (doubling).
            size = max(self.capacity, n + 1) if n < self.capacity else 2 * n
            slab = np.empty((size, *shape), dtype=dtype)
            slab[:n] = self._slab[:n]
            self._slab = slab
        self._used = n + 1
        return n


def first_level_ancestor(tree) -> np.ndarray:
    """(n_nodes,) the level-1 node above every node (itself for level-1 nodes), as an index 0 … |S_1|-1."""
    node = np.arange(tree.n_nodes)
    anc = node.copy()
    parent = np.asarray(tree.parent)
    for _ in range(int(tree.n_levels)):
        up = parent[anc]
        anc = np.where(up >= 0, up, anc)
    return anc - int(tree.level_offsets[0])


def edge_rows(edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The nonzero pixels of a 2D edge image by rows: (columns int32 in row-major order, row_start (H + 1,))."""
    ys, xs = np.nonzero(edges)
    row_start = np.zeros(edges.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(ys, minlength=edges.shape[0]), out=row_start[1:])
    return np.ascontiguousarray(xs, dtype=np.int32), row_start


def bidirectional_chamfer(
    match, features, leaf_dts: LeafDistanceTransforms, exemplar_size, stacked=None, n_threads: int = 1
) -> np.ndarray:
    """(K,) O of §3.5 for the matches of one camera: mean of exemplar→image (O_L) and image→exemplar chamfer.

    ``stacked`` : (DTs, slot per match) from ``leaf_dts.stack`` when the caller has stacked already (the
    image→exemplar kernel then only reads the cache).  ``n_threads`` : chunks of the matches scored side
    by side (each match's sum is the same).
    """
    if len(match) == 0:
        return np.zeros(0)
    dts, slot = leaf_dts.stack(match.node) if stacked is None else stacked
    edge_x, row_start = edge_rows(features.edges)
    w, h = (int(s) for s in exemplar_size)
    ax, ay = int(np.floor((w - 1) / 2.0)), int(np.floor((h - 1) / 2.0))
    back = np.empty(len(match))
    order = np.argsort(slot, kind="stable")  # matches of one leaf together: its DT stays in cache
    xs, ys = match.x.astype(np.int64), match.y.astype(np.int64)

    def part(a: int, b: int) -> None:
        _k.image_to_exemplar_chamfer(
            edge_x, row_start, dts, float(leaf_dts.dt_scale), slot, xs, ys, ax, ay, EMPTY_WINDOW_PENALTY_PX,
            order[a:b], back,
        )  # fmt: skip

    run_jobs(part, chunk_bounds(len(match), n_threads if len(match) >= 4096 else 1), n_threads)
    return 0.5 * (np.asarray(match.chamfer, np.float64) + back)


def _rank_order(score: np.ndarray, n_poses: np.ndarray, limit: int) -> np.ndarray:
    """The first matches of ``np.argsort(-score, kind="stable")``, enough to hold ``limit`` poses.

    Every leaf holds at least one pose, so the ``limit`` best matches are enough: they are found by a
    partition (ties to the lower index, as the stable sort) and only they are sorted.
    """
    if score.size > limit and not np.isnan(score).any():
        top = top_k_indices(score, limit)
        order = top[np.argsort(-score[top], kind="stable")]
        if int(n_poses[order].sum()) >= limit:
            return order
    return np.argsort(-score, kind="stable")


#: Weights of the eq. 7 NMS grid's feature for the keypoints B: the left arm's keypoints minus the right arm's.
_ARMS_DIFFERENCE = np.array(
    [1.0 if k.startswith("l_") else -1.0 if k.startswith("r_") else 0.0 for k in KEYPOINT_NAMES]
)


def _nms_bin_weights(n_keypoints: int) -> np.ndarray:
    """Weights of the eq. 7 NMS grid's feature: the left arm's keypoints minus the right arm's.

    Poses that pass the NMS differ mostly in their arms, so this spreads them over many more cells than the
    mean keypoint does (seq05 frames, 37 000 poses of K_PosSel: 10 instead of 51 kept poses visited per
    candidate).  Other keypoint sets: the mean keypoint.
    """
    return _ARMS_DIFFERENCE if n_keypoints == _ARMS_DIFFERENCE.size else np.ones(n_keypoints)


def nms_pose_distance(keypoints: np.ndarray, threshold_cm: float, max_keep: int) -> np.ndarray:
    """Indices kept by greedy eq. 7 non-maximum suppression (keypoints (N, 8, 3) m, best first)."""
    kp = np.ascontiguousarray(keypoints, dtype=np.float64)
    keep = np.empty(min(kp.shape[0], int(max_keep)), np.int64)
    n = _k.nms_pose_distance(kp, float(threshold_cm) / 100.0, int(max_keep), _nms_bin_weights(kp.shape[1]), keep)
    return keep[:n]


def select_poses(
    matches,
    features,
    *,
    tree,
    grid,
    model,
    leaf_dts: LeafDistanceTransforms,
    exemplar_size,
    approx_root: np.ndarray,
    pdfs=None,
    k_pos_sel: int = 30000,
    u_pos_sel_cm: float = 1.25,
    max_candidates: int | None = None,
    n_threads: int = 1,
) -> PoseCandidates:
    """Rank the poses of all cameras' matches by eq. 6 and keep the K_PosSel best after eq. 7 NMS.

    ``matches`` / ``features`` : per camera MatchResult and CameraFeatures;
    ``approx_root`` (3,) m: the blob's upper-body centre (sets each camera's
    azimuth for the camera-relative → world conversion); ``pdfs`` : trained
    SelectionPdfs, or None to rank by −O; ``n_threads`` : chunks of each camera's
    matches scored side by side (results do not depend on it); ``max_candidates`` : poses (counting a
    camera's repeats) expanded first, 4 K_PosSel by default; the expansion doubles until K_PosSel poses
    survive eq. 7 or every match is expanded (the result does not depend on it).
    """
    ancestor = first_level_ancestor(tree)
    leaf0 = int(tree.level_offsets[-2])  # leaves are the last level's nodes
    leaf_offsets = np.asarray(tree.leaf_offsets)
    if len(features) != len(matches):
        raise ValueError(f"got {len(matches)} match results but {len(features)} camera features (one per camera)")
    active = [c for c, m in enumerate(matches) if len(m)]
    # One cache call for every camera's leaves, then the cameras' chamfer kernels side by side.
    obs_of = {}
    if active:
        dts, slot = leaf_dts.stack(np.concatenate([matches[c].node for c in active]))
        ends = np.cumsum([len(matches[c]) for c in active])
        slots = np.split(slot, ends[:-1])

        # Camera after camera, each one's matches in chunks over the threads (no core idles at the end).
        for i, c in enumerate(active):
            obs_of[c] = bidirectional_chamfer(
                matches[c], features[c], leaf_dts, exemplar_size, (dts, slots[i]), n_threads=n_threads
            )
    rows = []
    for c, (m, f) in enumerate(zip(matches, features, strict=True)):
        if len(m) == 0:
            continue
        obs = obs_of[c]
        k = m.node - leaf0
        n_s = leaf_offsets[k + 1] - leaf_offsets[k]
        if pdfs is None:
            score = -obs
        else:
            score = pdfs.log_posterior(obs, ancestor[m.node], n_s, grid.n_poses)
        root_px = f.to_full(m.root_xy())
        rows.append((np.full(len(m), c), m.node, k, n_s, obs, score, root_px))
    if not rows:
        empty = np.zeros(0)
        return PoseCandidates(
            np.zeros((0, 13)),
            empty.astype(np.int64),
            empty.astype(np.int64),
            np.zeros((0, 2)),
            empty.astype(np.int64),
            empty,
            empty,
        )
    cam, node, k, n_s, obs, score, root_px = (np.concatenate(col) for col in zip(*rows, strict=True))
    # Eq. 6 ranks the poses of all matches, eq. 7 suppresses, K_PosSel are kept.  Expanded lazily: the best
    # matches' poses (4 K_PosSel to start, counting repeats), and twice as many until K_PosSel survive eq. 7
    # or every match is in.  Greedy NMS keeps a prefix's survivors when the list grows, so this is the NMS of
    # the whole ranking, truncated.  Each growth converts only the poses it adds.
    n_take = int(max_candidates or 4 * k_pos_sel)
    leaf_pose_ids = np.asarray(tree.leaf_pose_ids)
    root0 = np.asarray(approx_root, np.float64)
    n_done = 0  # matches of the ranking expanded so far
    rep = np.zeros(0, np.int64)
    pose_id = np.zeros(0, np.int64)
    seen = np.zeros(len(features) * int(grid.n_poses), dtype=np.bool_)  # (camera, pose) keys expanded so far
    world = np.zeros((0, 13))
    kp = np.zeros((0, 8, 3))
    while True:
        order = _rank_order(score, n_s, n_take)  # a prefix of the stable ranking: it extends the last one
        upto = int(np.searchsorted(np.cumsum(n_s[order]), n_take)) + 1
        complete = min(upto, order.size) >= score.size
        new = order[n_done:upto]
        n_done = max(n_done, min(upto, order.size))
        rep_n = np.repeat(new, n_s[new])
        starts = leaf_offsets[k[new]]
        within = np.arange(rep_n.size) - np.repeat(np.cumsum(n_s[new]) - n_s[new], n_s[new])
        pid_n = leaf_pose_ids[np.repeat(starts, n_s[new]) + within]
        if u_pos_sel_cm > 0.0:
            # One camera's matches of one leaf at other pixels expand to the same poses, and eq. 7 (root at 0)
            # finds them at distance 0 < u_PosSel: a repeat is suppressed by its first copy or by what
            # suppressed that copy.  Only first copies go on (the same kept poses; ~85 % of the expansion
            # repeats a pose).
            key_n = np.ascontiguousarray(cam[rep_n] * np.int64(grid.n_poses) + pid_n, dtype=np.int64)
            first = np.empty(key_n.size, np.int64)
            first = first[: _k.first_unseen(key_n, seen, first)]
            rep_n, pid_n = rep_n[first], pid_n[first]
        rel = grid.poses(pid_n)
        world_n = np.empty_like(rel)
        for c in np.unique(cam[rep_n]):
            sel = cam[rep_n] == c
            world_n[sel] = world_pose_from_relative(
                rel[sel], np.broadcast_to(root0, (int(sel.sum()), 3)), features[int(c)].camera
            )
        rep = np.concatenate([rep, rep_n])
        pose_id = np.concatenate([pose_id, pid_n])
        world = np.concatenate([world, world_n])
        kp = np.concatenate([kp, body_keypoints(model, world_n, np.zeros((world_n.shape[0], 3)))])
        if pose_id.size < k_pos_sel and not complete:
            n_take *= 2  # not even K_PosSel distinct poses yet
            continue
        keep = nms_pose_distance(kp, u_pos_sel_cm, k_pos_sel)
        if keep.size >= k_pos_sel or complete:
            break
        n_take *= 2
    idx = rep[keep]
    return PoseCandidates(
        pose=world[keep],
        pose_id=pose_id[keep],
        camera=cam[idx].astype(np.int64),
        root_px=root_px[idx],
        leaf=node[idx].astype(np.int64),
        chamfer=obs[idx],
        score=score[idx],
    )
