"""The hybrid 2D pose exemplar tree of Fig. 4 (§3.4.2) and its array form.

Construction (:func:`build_hybrid_tree`), exactly as Fig. 4:

(a) the N* exemplars of the coarser grid form S_{L*}; they are grouped by
    appearance (:func:`mvpose.library.appearance_clustering.cluster_levels`)
    into levels L*-1 ... 1, |S_l| ≈ N* / B^(L*-l);
(b) every allowable pose's exemplar is assigned to its nearest S_{L*}
    prototype (bi-directional chamfer) by a beam search down the top tree
    (the ``beam`` best nodes per level, plus optional pose-space ``hints``
    at level L*), in chunks rendered on demand; a coarse pose is assigned to
    its own node (distance 0);
(c) each S_{L*} node's assigned exemplars are grouped the same way into
    levels L*+1 ... L (≈ B children per node, B^(L-L*) clusters of the
    assigned poses at level L); the poses themselves (level L+1) are
    (d) discarded: each leaf s of S_L keeps the pose ids Π_s of its cluster.

:class:`ExemplarTree` holds plain arrays, nodes in breadth-first order
(level by level, children of a node contiguous), so that matching (§3.4.3)
and the §3.6.1 look-ups can memory-map them from the library file.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from mvpose.library import _tree_kernels as _k
from mvpose.library.appearance_clustering import cluster_levels
from mvpose.library.exemplars import ContourSet, ExemplarSet, chamfer_pairs

_DTYPES = {
    "level": np.int32,
    "parent": np.int64,
    "first_child": np.int64,
    "n_children": np.int64,
    "prototype": np.int64,
    "contour_offsets": np.int64,
    "contour_points": np.int16,
    "level_offsets": np.int64,
    "leaf_offsets": np.int64,
    "leaf_pose_ids": np.int64,
    "leaf_of_pose": np.int64,
    "pose_distance": np.float32,
}


@dataclass(frozen=True, eq=False)
class ExemplarTree:
    """Exemplar tree, n nodes in breadth-first order, L levels (1 = top).

    level : (n,) level of each node, 1 ... L (non-decreasing).
    parent : (n,) parent node, -1 at level 1.
    first_child, n_children : (n,) children range; leaves (level L) have none.
    prototype : (n,) pose id of the node's prototype exemplar.
    contour_offsets (n + 1,), contour_points (M, 2) int16 : the prototypes'
        contour points (x, y) px at library scale (CSR, see :class:`ContourSet`).
    level_offsets : (L + 1,) nodes of level l are ``level_offsets[l-1] : level_offsets[l]``.
    leaf_offsets (n_leaves + 1,), leaf_pose_ids (n_poses,) : Π_s of leaf k
        (node ``level_offsets[L-1] + k``) is ``leaf_pose_ids[leaf_offsets[k]:leaf_offsets[k+1]]``.
    leaf_of_pose : (n_poses,) leaf node of each pose id.
    pose_distance : (n_poses,) float32 bi-directional chamfer distance (px) of
        each pose's exemplar to its leaf prototype.
    """

    level: np.ndarray
    parent: np.ndarray
    first_child: np.ndarray
    n_children: np.ndarray
    prototype: np.ndarray
    contour_offsets: np.ndarray
    contour_points: np.ndarray
    level_offsets: np.ndarray
    leaf_offsets: np.ndarray
    leaf_pose_ids: np.ndarray
    leaf_of_pose: np.ndarray
    pose_distance: np.ndarray

    def __post_init__(self) -> None:
        for f in fields(self):
            a = np.ascontiguousarray(getattr(self, f.name), dtype=_DTYPES[f.name])
            if f.name == "contour_points":
                a = a.reshape(-1, 2)
            a.flags.writeable = False
            object.__setattr__(self, f.name, a)
        self.validate()

    # -- shape ------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return int(self.level.size)

    @property
    def n_levels(self) -> int:
        return int(self.level_offsets.size - 1)

    @property
    def n_poses(self) -> int:
        return int(self.leaf_of_pose.size)

    @property
    def level_sizes(self) -> np.ndarray:
        """(L,) |S_l| for l = 1 ... L."""
        return np.diff(self.level_offsets)

    @property
    def leaf_nodes(self) -> np.ndarray:
        return np.arange(self.level_offsets[-2], self.level_offsets[-1])

    @property
    def contours(self) -> ContourSet:
        return ContourSet(self.contour_offsets, self.contour_points)

    def children(self, node: int) -> np.ndarray:
        return np.arange(self.first_child[node], self.first_child[node] + self.n_children[node])

    def poses_of_leaf(self, node: int) -> np.ndarray:
        """Π_s: pose ids of leaf ``node``."""
        k = int(node) - int(self.level_offsets[-2])
        if not 0 <= k < self.level_sizes[-1]:
            raise ValueError(
                f"node {node} is not a leaf (leaves are nodes {self.level_offsets[-2]} .. {self.n_nodes - 1})"
            )
        return self.leaf_pose_ids[self.leaf_offsets[k] : self.leaf_offsets[k + 1]]

    def validate(self) -> None:
        """Raise ValueError when the arrays do not form a tree with consistent leaves."""
        n = self.n_nodes
        lo = self.level_offsets
        problems = []
        for name in ("parent", "first_child", "n_children", "prototype"):
            if getattr(self, name).shape != (n,):
                problems.append(f"{name} must have shape ({n},)")
        if self.contour_offsets.shape != (n + 1,) or self.contour_offsets[-1] != len(self.contour_points):
            problems.append("contour_offsets must be (n_nodes + 1,) ending at len(contour_points)")
        if lo.size < 2 or lo[0] != 0 or lo[-1] != n or np.any(np.diff(lo) <= 0):
            problems.append("level_offsets must increase strictly from 0 to n_nodes")
        if problems:
            raise ValueError("ExemplarTree: " + "; ".join(problems))
        expect_level = np.repeat(np.arange(1, lo.size), np.diff(lo))
        if not np.array_equal(self.level, expect_level):
            problems.append("level must follow level_offsets")
        top = self.level == 1
        if np.any(self.parent[top] != -1) or np.any(self.parent[~top] < 0):
            problems.append("parent must be -1 exactly at level 1")
        inner = self.level < self.n_levels
        if np.any(self.n_children[inner] < 1) or np.any(self.n_children[~inner] != 0):
            problems.append("every non-leaf node needs children and leaves have none")
        kids = np.flatnonzero(~top)
        par = self.parent[kids]
        if kids.size and (
            np.any(self.level[par] != self.level[kids] - 1)
            or np.any(kids < self.first_child[par])
            or np.any(kids >= self.first_child[par] + self.n_children[par])
        ):
            problems.append("children ranges disagree with parent")
        if int(self.n_children.sum()) != kids.size:
            problems.append("children ranges must cover every node below level 1 once")
        n_leaves = int(lo[-1] - lo[-2])
        if self.leaf_offsets.shape != (n_leaves + 1,) or self.leaf_offsets[-1] != self.leaf_pose_ids.size:
            problems.append("leaf_offsets must be (n_leaves + 1,) ending at len(leaf_pose_ids)")
        elif self.leaf_pose_ids.size != self.n_poses or self.pose_distance.shape != (self.n_poses,):
            problems.append("leaf_pose_ids and pose_distance must hold every pose once")
        else:
            leaf_k = np.repeat(np.arange(n_leaves), np.diff(self.leaf_offsets))
            if not np.array_equal(np.sort(self.leaf_pose_ids), np.arange(self.n_poses)) or not np.array_equal(
                self.leaf_of_pose[self.leaf_pose_ids], leaf_k + lo[-2]
            ):
                problems.append("leaf_of_pose must be the leaf that lists each pose, every pose exactly once")
        if problems:
            raise ValueError("ExemplarTree: " + "; ".join(problems))

    # -- arrays -----------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays (for the HDF5 library file); :meth:`from_arrays` inverts it."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_arrays(cls, arrays) -> ExemplarTree:
        missing = [f.name for f in fields(cls) if f.name not in arrays]
        if missing:
            raise ValueError(f"ExemplarTree.from_arrays: missing arrays {missing}")
        return cls(**{f.name: np.asarray(arrays[f.name]) for f in fields(cls)})


# -- assembly from per-level build lists --------------------------------------
class _Nodes:
    """Nodes collected in build order: level, parent (build id), prototype pose, contour."""

    def __init__(self) -> None:
        self.level: list[np.ndarray] = []
        self.parent: list[np.ndarray] = []
        self.proto: list[np.ndarray] = []
        self.contours: list[ContourSet] = []
        self.n = 0

    def add(self, level: int, parent, proto_pose, contours: ContourSet) -> np.ndarray:
        proto_pose = np.asarray(proto_pose, dtype=np.int64).reshape(-1)
        k = proto_pose.size
        self.level.append(np.full(k, level, dtype=np.int64))
        self.parent.append(np.broadcast_to(np.asarray(parent, dtype=np.int64), (k,)).copy())
        self.proto.append(proto_pose)
        self.contours.append(contours)
        ids = np.arange(self.n, self.n + k)
        self.n += k
        return ids


def _hierarchy_nodes(nodes: _Nodes, hier, ex: ExemplarSet, proto_pose_of, top_level: int, top_parent) -> np.ndarray:
    """Add the levels of a :func:`cluster_levels` result (hier[0] clusters the items).

    Level of hier[j] = top_level + len(hier) - 1 - j; hier[-1]'s nodes get
    ``top_parent``.  Returns the build id of the node holding each item of hier[0].
    """
    parent = np.asarray(top_parent)
    ids_above = None
    for j in range(len(hier) - 1, -1, -1):
        _labels, protos = hier[j]
        level = top_level + len(hier) - 1 - j
        par = parent if ids_above is None else ids_above[hier[j + 1][0]]
        ids_above = nodes.add(level, par, proto_pose_of(protos), ex.contours.subset(protos))
    return ids_above[hier[0][0]]


def _layout(nodes: _Nodes, leaf_build_of_pose: np.ndarray, pose_distance: np.ndarray) -> ExemplarTree:
    level = np.concatenate(nodes.level)
    parent = np.concatenate(nodes.parent)
    proto = np.concatenate(nodes.proto)
    contours = ContourSet.concatenate(nodes.contours)
    n = level.size
    new_of_old = np.empty(n, dtype=np.int64)
    order = []
    done = 0
    for lev in range(1, int(level.max()) + 1):
        ids = np.flatnonzero(level == lev)
        key = np.full(ids.size, -1, dtype=np.int64) if lev == 1 else new_of_old[parent[ids]]
        ids = ids[np.argsort(key, kind="stable")]
        new_of_old[ids] = np.arange(done, done + ids.size)
        done += ids.size
        order.append(ids)
    order = np.concatenate(order)
    lev_new = level[order]
    par_new = np.where(parent[order] >= 0, new_of_old[np.maximum(parent[order], 0)], -1)
    n_children = np.bincount(par_new[par_new >= 0], minlength=n)
    first_child = np.full(n, n, dtype=np.int64)
    kids = np.flatnonzero(par_new >= 0)
    np.minimum.at(first_child, par_new[kids], kids)
    first_child[n_children == 0] = 0
    n_levels = int(lev_new.max())
    level_offsets = np.searchsorted(lev_new, np.arange(1, n_levels + 2), side="left")
    leaf_of_pose = new_of_old[leaf_build_of_pose]
    first_leaf = level_offsets[-2]
    leaf_pose_ids = np.argsort(leaf_of_pose, kind="stable")
    leaf_offsets = np.zeros(level_offsets[-1] - first_leaf + 1, dtype=np.int64)
    np.cumsum(np.bincount(leaf_of_pose - first_leaf, minlength=leaf_offsets.size - 1), out=leaf_offsets[1:])
    c = contours.subset(order)
    return ExemplarTree(
        lev_new, par_new, first_child, n_children, proto[order], c.offsets, c.points, level_offsets,
        leaf_offsets, leaf_pose_ids, leaf_of_pose, pose_distance,
    )  # fmt: skip


def level_sizes(n_star: int, branching: int, l_star: int) -> list[int]:
    """|S_l| ≈ N* / B^(L*-l) for l = 1 ... L* (at least 1)."""
    return [max(1, round(n_star / branching ** (l_star - lev))) for lev in range(1, l_star + 1)]


# -- building -----------------------------------------------------------------
def _chunks(n: int, size: int) -> list[np.ndarray]:
    return [np.arange(s, min(n, s + size)) for s in range(0, n, size)]


def _run(tasks, n_jobs: int):
    """Run callables (joblib threads over nogil kernels when n_jobs > 1), yielding results in order."""
    if n_jobs <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield t()
        return
    from joblib import Parallel, delayed

    yield from Parallel(n_jobs=n_jobs, backend="threading", return_as="generator")(delayed(t)() for t in tasks)


def render_in_chunks(source, ids, chunk_size: int, n_jobs: int = 1) -> ExemplarSet:
    """``source.render(ids)`` in chunks (threads), concatenated."""
    ids = np.asarray(ids, dtype=np.int64)
    parts = [ids[c] for c in _chunks(ids.size, chunk_size)]
    return ExemplarSet.concatenate(_run([lambda p=p: source.render(p) for p in parts], n_jobs))


@dataclass(frozen=True)
class TopTree:
    """Levels 1 ... L* in breadth-first form, for the beam assignment.

    first_child, n_children, proto (index into the coarse exemplar set) per
    node; n_first nodes at level 1; ``node_of_coarse``: the S_{L*} node of each coarse exemplar.
    """

    first_child: np.ndarray
    n_children: np.ndarray
    proto: np.ndarray
    n_first: int
    n_levels: int
    node_of_coarse: np.ndarray


def beam_assign(top: TopTree, coarse: ExemplarSet, queries: ExemplarSet, beam: int = 8, hints=None):
    """Nearest S_{L*} exemplar (index into ``coarse``) of each query exemplar and its distance (px).

    Beam search down the top tree: at each level the ``beam`` best nodes
    are kept and their children compared, O(|S_1| + beam B (L*-1)) distances
    per query.  ``hints`` (Q, h) coarse indices (-1 = none) are compared at level L* too.
    """
    q, p = queries.contours, coarse.contours
    nq = len(queries)
    if hints is None:
        h = np.full((nq, 0), -1, dtype=np.int64)
    else:
        hc = np.asarray(hints, dtype=np.int64).reshape(nq, -1)
        h = np.where(hc >= 0, top.node_of_coarse[np.maximum(hc, 0)], -1)
    out_node = np.empty(nq, dtype=np.int64)
    out_dist = np.empty(nq, dtype=np.float64)
    _k.beam_assign(
        q.offsets, queries.linear_points(), queries.flat_dts(), queries.dt_scale,
        p.offsets, coarse.linear_points(), coarse.flat_dts(), coarse.dt_scale,
        coarse.empty_distance, top.proto, top.first_child, top.n_children, top.n_first, top.n_levels,
        max(1, int(beam)), np.ascontiguousarray(h), out_node, out_dist,
    )  # fmt: skip
    return top.proto[out_node], out_dist


def build_top_tree(coarse: ExemplarSet, config, *, seed=None, progress=None, **options) -> tuple[list, TopTree]:
    """Step (a): appearance hierarchy over the N* coarse exemplars (levels L*-1 ... 1).

    ``progress(done, total)`` advances per clustering round (see :func:`cluster_levels`).
    """
    n_star = len(coarse)
    sizes = level_sizes(n_star, config.branching, config.l_star)
    hier = cluster_levels(
        coarse, sizes[-2::-1], seed=config.seed if seed is None else seed, progress=progress, **options
    )
    nodes = _Nodes()
    top_idx = np.arange(n_star)
    if hier:
        leaf_build = _hierarchy_nodes(nodes, hier, coarse, lambda p: p, 1, -1)
        nodes.add(config.l_star, leaf_build, top_idx, coarse.contours)
    else:
        nodes.add(1, -1, top_idx, coarse.contours)
    t = _layout(nodes, np.arange(nodes.n - n_star, nodes.n), np.zeros(n_star, np.float32))
    proto = t.prototype.copy()  # coarse indices here
    node_of_coarse = np.empty(n_star, dtype=np.int64)
    lo = t.level_offsets[-2]
    node_of_coarse[proto[lo:]] = np.arange(lo, t.n_nodes)
    top = TopTree(t.first_child.copy(), t.n_children.copy(), proto, int(t.level_sizes[0]), t.n_levels, node_of_coarse)
    return [t], top


def _top_to_arrays(t: ExemplarTree, top: TopTree) -> dict[str, np.ndarray]:
    arrays = {f"t_{k}": v for k, v in t.to_arrays().items()}
    for f in fields(top):
        arrays[f"top_{f.name}"] = np.asarray(getattr(top, f.name))
    return arrays


def _top_from_arrays(arrays) -> tuple[ExemplarTree, TopTree]:
    t = ExemplarTree.from_arrays({k[2:]: v for k, v in arrays.items() if k.startswith("t_")})
    kw = {f.name: np.asarray(arrays[f"top_{f.name}"]) for f in fields(TopTree)}
    kw["n_first"], kw["n_levels"] = int(kw["n_first"]), int(kw["n_levels"])
    return t, TopTree(**kw)


def _chunked(store, step: str, n: int, work, n_jobs: int, progress) -> list[dict[str, np.ndarray]]:
    """``work(i)`` for i < n, in order; saved per chunk and resumed through ``store`` (a ChunkStore) if given."""
    if store is not None:
        return store.run(step, n, work, n_jobs=n_jobs, progress=progress)
    if progress is not None:
        progress(step, 0, n)
    out = []
    for r in _run([lambda i=i: work(i) for i in range(n)], n_jobs):
        out.append(r)
        if progress is not None:
            progress(step, len(out), n)
    return out


def build_hybrid_tree(
    source,
    coarse_ids,
    config,
    *,
    beam: int = 8,
    hints: Callable[[np.ndarray], np.ndarray] | None = None,
    chunk_size: int = 20000,
    n_jobs: int = 1,
    progress: Callable[[str, int, int], None] | None = None,
    store=None,
    **options,
) -> ExemplarTree:
    """Build the hybrid exemplar tree of Fig. 4 (§3.4.2) over all poses of ``source``.

    ``source`` : object with ``n_poses`` and ``render(ids) -> ExemplarSet``
    (e.g. :class:`mvpose.library.exemplars.PoseArraySource`); pose ids are
    0 ... n_poses-1.  ``coarse_ids`` : the N* pose ids of the coarser grid
    (they must be allowable poses, i.e. ids of ``source``).  ``config`` :
    :class:`TreeConfig` (branching B, l_star L*, levels L, seed).
    ``hints(ids) -> (M, h)`` optional positions in ``coarse_ids`` of pose-space
    neighbours, compared with the beam's candidates.  ``progress(step, done,
    total)`` advances per chunk of each phase ("coarse exemplars", "top tree",
    "assignment", "sub-trees").  ``store`` : optional
    :class:`mvpose.library.chunk_store.ChunkStore` (keyed by everything that
    decides the tree, chunk_size included): the top tree, each chunk's
    assignment and each group's sub-trees are saved as they finish, and a
    rerun after an interruption redoes only the missing ones (same tree).
    ``options`` go to :func:`cluster_exemplars` (max_iter, prototype, ...).
    """
    coarse_ids = np.asarray(coarse_ids, dtype=np.int64).reshape(-1)
    n_poses = int(source.n_poses)
    if coarse_ids.size == 0 or coarse_ids.min() < 0 or coarse_ids.max() >= n_poses:
        raise ValueError(f"coarse_ids must be non-empty pose ids in [0, {n_poses})")
    if np.unique(coarse_ids).size != coarse_ids.size:
        raise ValueError("coarse_ids must be distinct pose ids")
    if config.l_star >= config.levels:
        raise ValueError(f"tree.l_star ({config.l_star}) must be smaller than tree.levels ({config.levels})")
    n_star = coarse_ids.size
    step = progress or (lambda _s, _d, _n: None)

    # (a) the coarse exemplars (re-rendered on a rerun: cheap) and the top tree
    parts = _chunks(n_star, chunk_size)
    coarse = ExemplarSet.concatenate(
        _chunked(None, "coarse exemplars", len(parts), lambda i: source.render(coarse_ids[parts[i]]), n_jobs, progress)
    )
    if store is not None and store.has("top tree", 0):
        top_tree, top = _top_from_arrays(store.load("top tree", 0))
        step("top tree", 1, 1)
    else:
        (top_tree,), top = build_top_tree(coarse, config, progress=lambda d, n: step("top tree", d, n), **options)
        if store is not None:
            store.save("top tree", 0, _top_to_arrays(top_tree, top))

    # (b) assignment of every pose's exemplar to its nearest S_{L*} exemplar
    chunks = _chunks(n_poses, chunk_size)

    def assign(i):
        ids = chunks[i]
        h = None if hints is None else hints(ids)
        pos, _ = beam_assign(top, coarse, source.render(ids), beam, h)
        return {"pos": pos.astype(np.int32 if n_star < 2**31 else np.int64)}

    res = _chunked(store, "assignment", len(chunks), assign, n_jobs, progress)
    assigned = np.concatenate([r["pos"] for r in res]).astype(np.int64) if res else np.zeros(0, np.int64)
    assigned[coarse_ids] = np.arange(n_star)

    # (c) sub-trees, (d) leaves = clusters of assigned poses at level L
    order = np.argsort(assigned, kind="stable")
    starts = np.zeros(n_star + 1, dtype=np.int64)
    np.cumsum(np.bincount(assigned, minlength=n_star), out=starts[1:])
    sub_sizes = [config.branching ** (lev - config.l_star) for lev in range(config.levels, config.l_star, -1)]
    groups, g0 = [], 0
    for g in range(1, n_star + 1):
        if starts[g] - starts[g0] >= chunk_size or g == n_star:
            groups.append((g0, g))
            g0 = g

    def subtrees(i):
        """The sub-tree nodes of group i (local build ids; a top-node parent t is stored as -(t + 2))."""
        g0, g1 = groups[i]
        ids = order[starts[g0] : starts[g1]]
        ex = source.render(ids)
        local = _Nodes()
        leaf = np.empty(ids.size, dtype=np.int64)
        dist = np.empty(ids.size, dtype=np.float32)
        for p in range(g0, g1):
            members = np.arange(starts[p], starts[p + 1]) - starts[g0]
            hier = cluster_levels(ex, sub_sizes, members, seed=config.seed + 104729 * p, **options)
            dist[members] = chamfer_pairs(ex, members, ex, hier[0][1][hier[0][0]])
            top_parent = -(int(top.node_of_coarse[p]) + 2)
            leaf[members] = _hierarchy_nodes(local, hier, ex, lambda q: ids[q], config.l_star + 1, top_parent)
        c = ContourSet.concatenate(local.contours)
        return {
            "pose_ids": ids, "leaf": leaf, "dist": dist, "level": np.concatenate(local.level),
            "parent": np.concatenate(local.parent), "proto": np.concatenate(local.proto),
            "c_offsets": c.offsets, "c_points": c.points,
        }  # fmt: skip

    res = _chunked(store, "sub-trees", len(groups), subtrees, n_jobs, progress)
    nodes = _Nodes()  # build id of a top node = its breadth-first id in top_tree
    lo = top_tree.level_offsets
    for lev in range(1, top_tree.n_levels + 1):
        sel = np.arange(lo[lev - 1], lo[lev])
        nodes.add(lev, top_tree.parent[sel], coarse_ids[top_tree.prototype[sel]], top_tree.contours.subset(sel))
    leaf_build = np.empty(n_poses, dtype=np.int64)
    pose_distance = np.empty(n_poses, dtype=np.float32)
    for r in res:
        base = nodes.n
        par = np.asarray(r["parent"], dtype=np.int64)
        nodes.level.append(np.asarray(r["level"], dtype=np.int64))
        nodes.parent.append(np.where(par < 0, -par - 2, par + base))
        nodes.proto.append(np.asarray(r["proto"], dtype=np.int64))
        nodes.contours.append(ContourSet(r["c_offsets"], r["c_points"]))
        nodes.n += r["level"].size
        leaf_build[r["pose_ids"]] = r["leaf"] + base
        pose_distance[r["pose_ids"]] = r["dist"]
    return _layout(nodes, leaf_build, pose_distance)
