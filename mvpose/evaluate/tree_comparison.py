"""Fig. 9 (§4.1): the hybrid exemplar tree against the joint-angle k-means tree, by correct pose hypotheses.

The paper assesses a tree "by performing the single-view pose hypothesis
generation stage (Sect. 3.4) with the same tree-level specific thresholds
τ_l, and by evaluating the 3D pose hypotheses associated with the top ranked
2D pose exemplars"; a 3D pose is *correct* when its eq. 7 error to the ground
truth is below 10 cm.  Here, per frame and camera:

1. pre-processing (§3.3) and hierarchical matching (§3.4.3) exactly as the
   cascade runs them (:class:`mvpose.estimate.single_frame.SingleFramePipeline`'s
   pre-processor, :func:`mvpose.estimate.hierarchical_matching.matcher_from_library`
   per library); one pre-processing pass serves every tree, so all trees see
   the same distance transforms;
2. the matched leaves are ranked by their posterior (eq. 5; −O_L in the
   untrained fallback, where both trees get the same chamfer thresholds); a
   leaf matched at several locations counts once, at its best rank (the
   location plays no part below);
3. for each N of ``top_n``, the poses Π_s of the N best leaves are turned into
   world poses as pose selection does (§3.5: the camera-relative torso
   rotation ψt plus the camera's ground-plane azimuth seen from the root,
   :func:`mvpose.estimate.camera_relative.world_pose_from_relative`) and
   **placed at the ground-truth root**: this isolates the tree's quality
   from localisation (the exemplar's image position and the blob's depth
   play no part);
4. eq. 7 (:func:`mvpose.body.pose_distance.keypoint_distance_cm`) between the
   generic body's keypoints of each pose and the ground-truth keypoints of
   ``groundtruth.csv`` (the actor's own body, so even the exact pose keeps
   the few centimetres of the body-shape difference); a pose is correct below
   each threshold of ``thresholds_cm`` (the paper's 10 cm first).

The counts (correct poses, extracted poses = Σ |Π_s| over the top-N leaves,
leaves available, the best error among them) are averaged over all (frame,
camera) views that have features; a view with fewer matched leaves than N
uses all it has.  The eq. 7 errors of a view are computed once, in batches,
for the poses of its max(top_n) best leaves; each N is then a prefix sum.  The
forward kinematics of a grid pose is done once (:class:`GridKeypoints`): a
world pose at the root is the relative pose's keypoints turned by the
azimuth about the vertical through the root (see :func:`leaf_pose_errors_cm`).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpose.body.kinematics import keypoints as body_keypoints
from mvpose.body.pose_distance import keypoint_distance_cm
from mvpose.errors import MvposeError
from mvpose.evaluate.pose_errors import CORRECT_CM

#: Numbers of top-ranked leaf exemplars of Fig. 9's x axis (values above a tree's leaf count saturate).
DEFAULT_TOP_N = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000)
#: Poses per forward-kinematics batch (bounds the memory of the (n, 15, 4, 4) part transforms).
POSE_BATCH = 50_000
#: Grids up to this size get the keypoints of all their poses computed once (24 float64 per pose).
PRECOMPUTE_MAX_POSES = 2_000_000

Progress = Callable[[int, int, int], None]


@dataclass(frozen=True, eq=False)
class TreeComparison:
    """Fig. 9's numbers for T trees over V views (frame, camera), C thresholds and K values of N.

    trees : (T,) names, the first one is the numerator of the ratios (the hybrid tree).
    libraries : (T,) library paths.  level_sizes : per tree, |S_l| for l = 1 … L.
    top_n : (K,) numbers of top-ranked leaf exemplars.  thresholds_cm : (C,) "correct" thresholds of
    eq. 7 (cm), the paper's 10 cm first.  views : (V, 2) int64 (frame, camera index in the sequence).
    correct_per_view : (T, V, C, K) int64 correct poses among the top-N leaves' poses.
    extracted_per_view : (T, V, K) int64 poses of the top-N leaves (Σ |Π_s|).
    leaves_per_view : (T, V, K) int64 leaves used (min(N, matched leaves)).
    best_error_cm : (T, V, K) float64 smallest eq. 7 error among those poses (NaN: none).
    matched_leaves : (T, V) int64 distinct leaves matched per view.
    frames_without_features : frames with ground truth in which pre-processing found no subject.
    matching : per tree, the survival rule of the traversal (fallback chamfer thresholds or τ_l).
    seconds : wall time per part ("preprocess", "matching:<tree>", "errors:<tree>", "comparison" = all of it).
    """

    trees: tuple[str, ...]
    libraries: tuple[str, ...]
    level_sizes: tuple[tuple[int, ...], ...]
    top_n: np.ndarray
    thresholds_cm: np.ndarray
    views: np.ndarray
    correct_per_view: np.ndarray
    extracted_per_view: np.ndarray
    leaves_per_view: np.ndarray
    best_error_cm: np.ndarray
    matched_leaves: np.ndarray
    frames_without_features: tuple[int, ...] = ()
    matching: tuple[str, ...] = ()
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def n_views(self) -> int:
        return int(self.views.shape[0])

    def correct(self, threshold: int = 0) -> np.ndarray:
        """(T, K) mean correct poses per view at ``thresholds_cm[threshold]`` (Fig. 9a)."""
        return _mean_over_views(self.correct_per_view[:, :, threshold, :])

    @property
    def extracted(self) -> np.ndarray:
        """(T, K) mean extracted poses per view."""
        return _mean_over_views(self.extracted_per_view)

    @property
    def leaves(self) -> np.ndarray:
        """(T, K) mean leaves used per view."""
        return _mean_over_views(self.leaves_per_view)

    def ratio(self, threshold: int = 0, other: int = 1) -> np.ndarray:
        """(K,) correct poses of tree 0 over those of tree ``other`` (Fig. 9b; NaN where the latter is 0)."""
        c = self.correct(threshold)
        return _divide(c[0], c[other])

    def normalised_ratio(self, threshold: int = 0, other: int = 1) -> np.ndarray:
        """(K,) the ratio of the fractions correct/extracted (Fig. 9b's ratio normalised by extracted poses)."""
        c, e = self.correct(threshold), self.extracted
        return _divide(_divide(c[0], e[0]), _divide(c[other], e[other]))

    def to_dict(self) -> dict:
        """JSON-ready summary: per tree and threshold the mean curves, the ratios, and the per-view arrays."""

        def nums(a) -> list:
            return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, dtype=np.float64).ravel()]

        out: dict = {
            "trees": list(self.trees),
            "libraries": list(self.libraries),
            "level_sizes": {t: list(s) for t, s in zip(self.trees, self.level_sizes, strict=True)},
            "top_n": [int(n) for n in self.top_n],
            "thresholds_cm": nums(self.thresholds_cm),
            "n_views": self.n_views,
            "views": self.views.tolist(),
            "frames_without_features": list(self.frames_without_features),
            "matching": list(self.matching),
            "seconds": dict(self.seconds),
            "mean": {},
            "ratio": {},
            "normalised_ratio": {},
            "per_view": {},
        }
        for ti, t in enumerate(self.trees):
            out["mean"][t] = {
                "correct": {f"{th:g}": nums(self.correct(ci)[ti]) for ci, th in enumerate(self.thresholds_cm)},
                "extracted": nums(self.extracted[ti]),
                "leaves": nums(self.leaves[ti]),
                "best_error_cm": nums(_nanmean_over_views(self.best_error_cm[ti][None])[0]),
                "matched_leaves": float(self.matched_leaves[ti].mean()) if self.n_views else None,
            }
            out["per_view"][t] = {
                "correct": self.correct_per_view[ti].tolist(),
                "extracted": self.extracted_per_view[ti].tolist(),
                "matched_leaves": self.matched_leaves[ti].tolist(),
            }
        for ci, th in enumerate(self.thresholds_cm):
            out["ratio"][f"{th:g}"] = nums(self.ratio(ci))
            out["normalised_ratio"][f"{th:g}"] = nums(self.normalised_ratio(ci))
        return out

    def write_json(self, path: str | Path, **extra) -> Path:
        """Write :meth:`to_dict` (plus ``extra`` top-level keys, which take precedence) as compact JSON."""
        p = Path(path)
        p.write_text(json.dumps({**self.to_dict(), **extra}, separators=(",", ":")) + "\n")
        return p


def _mean_over_views(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape[1] == 0:
        return np.full((a.shape[0], *a.shape[2:]), np.nan)
    return a.mean(axis=1)


def _nanmean_over_views(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    n = np.isfinite(a).sum(axis=1)
    s = np.where(np.isfinite(a), a, 0.0).sum(axis=1)
    return _divide(s, n)


def _divide(a, b) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    out = np.full(np.broadcast(a, b).shape, np.nan)
    np.divide(a, b, out=out, where=b != 0)
    return out


def _check_top_n(top_n) -> np.ndarray:
    n = np.asarray(list(top_n), dtype=np.int64).reshape(-1)
    if n.size == 0 or np.any(n < 1) or np.any(np.diff(n) <= 0):
        raise ValueError(f"top_n must be increasing positive counts of leaf exemplars, got {list(top_n)}")
    return n


def _check_thresholds(thresholds_cm) -> np.ndarray:
    t = np.asarray(list(thresholds_cm), dtype=np.float64).reshape(-1)
    if t.size == 0 or not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise ValueError(f"thresholds_cm must be positive distances in cm, got {list(thresholds_cm)}")
    return t


def ranked_leaves(match) -> np.ndarray:
    """(M,) distinct leaf nodes of a :class:`~mvpose.estimate.hierarchical_matching.MatchResult`, best first.

    The matcher returns its detections best first (posterior of eq. 5, or −O_L in the fallback); a leaf found at
    several locations keeps its best-ranked one.
    """
    node = np.asarray(match.node, dtype=np.int64)
    _, first = np.unique(node, return_index=True)
    return node[np.sort(first)]


class GridKeypoints:
    """Keypoints B (8, 3) m of camera-relative grid poses with the root at the origin, by pose id.

    Grids of up to ``precompute_max_poses`` poses (the standard preset's 0.78 M: 150 MB) are run through forward
    kinematics once, on first use; larger ones per request, in batches of ``batch`` poses.
    """

    def __init__(self, model, grid, *, precompute_max_poses: int = PRECOMPUTE_MAX_POSES, batch: int = POSE_BATCH):
        self.model = model
        self.grid = grid
        self.batch = max(1, int(batch))
        self.precompute = int(grid.n_poses) <= int(precompute_max_poses)
        self._all: np.ndarray | None = None

    def _fk(self, ids: np.ndarray) -> np.ndarray:
        out = np.empty((ids.size, 8, 3))
        for a in range(0, ids.size, self.batch):
            b = min(ids.size, a + self.batch)
            out[a:b] = body_keypoints(self.model, self.grid.poses(ids[a:b]), np.zeros((b - a, 3)))
        return out

    def __call__(self, pose_ids) -> np.ndarray:
        ids = np.asarray(pose_ids, dtype=np.int64).reshape(-1)
        if not self.precompute:
            return self._fk(ids)
        if self._all is None:
            self._all = self._fk(np.arange(int(self.grid.n_poses), dtype=np.int64))
        return self._all[ids]


def leaf_pose_errors_cm(
    model,
    grid,
    tree,
    leaves,
    camera,
    root,
    groundtruth_keypoints,
    *,
    grid_keypoints: GridKeypoints | None = None,
    batch: int = POSE_BATCH,
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 7 errors (cm) of the poses Π_s of ``leaves`` (M,), in leaf order, and the (M + 1,) leaf offsets.

    The grid poses are camera-relative; as in pose selection (§3.5) each becomes the world pose
    ψt = wrap(ψt_rel + a), a = ``camera``'s ground-plane azimuth seen from ``root`` (3,) m
    (:func:`~mvpose.estimate.camera_relative.world_pose_from_relative`), placed at ``root``, and is compared
    with ``groundtruth_keypoints`` (8, 3) m.  Since R_t = Rz(ψt) Ry Rx and every part hangs below the torso,
    that pose's keypoints are root + Rz(a) B_rel with B_rel the keypoints of the relative pose at the origin, so
    the forward kinematics of a grid pose is done once (``grid_keypoints``, shared by views and trees) and each
    view costs a rotation per pose.  Poses of leaf j are ``errors[offsets[j]:offsets[j + 1]]``.
    """
    from mvpose.estimate.camera_relative import camera_azimuth

    leaves = np.asarray(leaves, dtype=np.int64).reshape(-1)
    leaf0 = int(tree.level_offsets[-2])
    k = leaves - leaf0
    n_leaves = int(tree.leaf_offsets.size - 1)
    if k.size and (k.min() < 0 or k.max() >= n_leaves):
        raise ValueError(f"leaves must be leaf nodes of the tree ({leaf0} … {leaf0 + n_leaves - 1})")
    root = np.asarray(root, dtype=np.float64).reshape(3)
    gt = np.asarray(groundtruth_keypoints, dtype=np.float64).reshape(8, 3)
    if not (np.isfinite(root).all() and np.isfinite(gt).all()):
        raise ValueError("root and groundtruth_keypoints must be finite")
    if grid_keypoints is None:
        grid_keypoints = GridKeypoints(model, grid, precompute_max_poses=0, batch=batch)
    lo = np.asarray(tree.leaf_offsets, dtype=np.int64)
    n_s = lo[k + 1] - lo[k]
    offsets = np.zeros(k.size + 1, dtype=np.int64)
    np.cumsum(n_s, out=offsets[1:])
    total = int(offsets[-1])
    errors = np.empty(total, dtype=np.float64)
    if total == 0:
        return errors, offsets
    # Pose ids of the leaves, concatenated in rank order (a vectorised CSR gather).
    within = np.arange(total) - np.repeat(offsets[:-1], n_s)
    pose_id = np.asarray(tree.leaf_pose_ids, dtype=np.int64)[np.repeat(lo[k], n_s) + within]
    a_z = float(camera_azimuth(camera, root[None])[0])
    c, s = np.cos(a_z), np.sin(a_z)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    target = gt - root  # compare in the root's frame: root + R B_rel - gt = R B_rel - (gt - root)
    step = max(1, int(batch))
    for a in range(0, total, step):
        b = min(total, a + step)
        kp = grid_keypoints(pose_id[a:b]) @ rot.T
        errors[a:b] = keypoint_distance_cm(kp, target[None])
    return errors, offsets


def top_n_counts(
    errors_cm, leaf_offsets, top_n, thresholds_cm=(CORRECT_CM,)
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Counts over the poses of the top-N leaves, from :func:`leaf_pose_errors_cm`'s output.

    Returns ``(correct (C, K), extracted (K,), leaves (K,), best_error_cm (K,))``: poses with error below each
    threshold (strictly), poses, leaves used (min(N, M)) and the smallest error (NaN when there is no pose).
    """
    e = np.asarray(errors_cm, dtype=np.float64).reshape(-1)
    off = np.asarray(leaf_offsets, dtype=np.int64).reshape(-1)
    n = _check_top_n(top_n)
    th = _check_thresholds(thresholds_cm)
    if off.size < 1 or off[0] != 0 or off[-1] != e.size or np.any(np.diff(off) < 0):
        raise ValueError("leaf_offsets must rise from 0 to len(errors_cm)")
    m = off.size - 1
    used = np.minimum(n, m)
    ends = off[used]  # poses of the top-`used` leaves: errors[:ends]
    below = np.zeros((th.size, e.size + 1), dtype=np.int64)
    np.cumsum(e[None, :] < th[:, None], axis=1, out=below[:, 1:])
    best = np.full(e.size + 1, np.nan)
    if e.size:
        best[1:] = np.minimum.accumulate(e)
    return below[:, ends], ends.copy(), used.astype(np.int64), best[ends]


@dataclass
class _TreeSide:
    """One library's tree, grid and matcher."""

    name: str
    path: Path
    tree: object
    grid: object
    matcher: object


def _open_side(name: str, path: Path, model, matching_config) -> tuple[_TreeSide, dict]:
    from mvpose.estimate.hierarchical_matching import matcher_from_library
    from mvpose.library.build import open_library

    lib = open_library(path, model=model)
    grid_arrays = {k: np.asarray(v) for k, v in lib.arrays("grid").items()}  # hashed below
    grid = lib.pose_grid()
    tree = lib.exemplar_tree()
    matcher = matcher_from_library(lib, matching_config)
    meta = json.loads(lib.attrs["grid_meta"])
    meta.pop("stats", None)  # build statistics (timings), not the grid
    digest = hashlib.sha256()
    for k in sorted(grid_arrays):
        digest.update(k.encode())
        digest.update(np.ascontiguousarray(grid_arrays[k]).tobytes())
    ident = {
        "grid": meta,
        "grid_sha256": digest.hexdigest(),
        "n_poses": int(grid.n_poses),
        "exemplars": lib.config["exemplars"],
    }
    return _TreeSide(name, Path(path), tree, grid, matcher), ident


def _survival_rule(matcher) -> str:
    """The matcher's per-level survival rule, in words (for reports)."""
    if matcher.likelihoods is None:
        return "untrained fallback: O_l <= " + ", ".join(f"{v:g}" for v in matcher.fallback_max_chamfer_px) + " px"
    return "posterior (eq. 5) >= tau_l = " + ", ".join(f"{v:.3g}" for v in matcher.tau)


def _groundtruth(seq_dir: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    from mvpose.sequence.pose_table import read_pose_table

    path = seq_dir / "groundtruth.csv"
    if not path.is_file():
        raise MvposeError(
            f"{path} does not exist: the tree comparison needs a sequence with ground truth (mvpose simulate)"
        )
    gt = read_pose_table(path)
    out = {}
    for i in np.flatnonzero(gt.person == 0):
        root, kp = gt.root[i], gt.keypoints[i]
        if np.isfinite(root).all() and np.isfinite(kp).all():
            out[int(gt.frame[i])] = (np.asarray(root, np.float64), np.asarray(kp, np.float64).reshape(8, 3))
    if not out:
        raise MvposeError(f"{path} holds no complete ground truth (root and keypoints) for person 0")
    return out


def compare_trees(
    sequence_dir: str | Path,
    libraries: Mapping[str, str | Path],
    config=None,
    *,
    frames: tuple[int, int | None] | None = None,
    top_n: Iterable[int] = DEFAULT_TOP_N,
    thresholds_cm: Iterable[float] = (CORRECT_CM,),
    n_jobs: int = 1,
    model=None,
    progress: Progress | None = None,
) -> TreeComparison:
    """Fig. 9's measure for the trees of ``libraries`` (name → library file; the first is the ratios' numerator).

    ``sequence_dir`` : a sequence folder with ``groundtruth.csv`` (``mvpose simulate``); ``config`` : an
    :class:`~mvpose.estimate.estimate_config.EstimateConfig` (pre-processing and matching settings; None: the
    paper's values); ``frames`` : (start, stop) of the sequence's frames (None: all).  The libraries must share the
    pose grid and the exemplar settings (one preset built with ``--tree hybrid`` and ``--tree kmeans``).
    ``progress(done, total, frame)`` is called after each frame.  See the module docstring for the measure; the
    3D poses are placed at the ground-truth root, which isolates the tree's quality from localisation.
    """
    from mvpose.body.body_model import load_body_model
    from mvpose.estimate.estimate_config import EstimateConfig
    from mvpose.estimate.single_frame import SingleFramePipeline
    from mvpose.sequence.sequence_folder import open_sequence

    t_start = time.perf_counter()
    if len(libraries) < 2:
        raise ValueError(f"libraries must name at least two trees to compare, got {list(libraries)}")
    names = tuple(str(k) for k in libraries)
    paths = tuple(Path(libraries[k]) for k in libraries)
    config = config or EstimateConfig()
    model = model or load_body_model()
    n = _check_top_n(top_n)
    th = _check_thresholds(thresholds_cm)
    seq_dir = Path(sequence_dir)
    gt = _groundtruth(seq_dir)

    sides, idents = [], []
    for name, path in zip(names, paths, strict=True):
        side, ident = _open_side(name, path, model, config.matching)
        sides.append(side)
        idents.append(ident)
    for name, ident in zip(names[1:], idents[1:], strict=True):
        if ident != idents[0]:
            raise MvposeError(
                f"library {libraries[name]} ({name!r}) does not share the pose grid and exemplar settings of "
                f"{paths[0]} ({names[0]!r}); build both from one preset (mvpose build-library --tree hybrid/kmeans)"
            )
    t_max = int(n[-1])
    grid_kp = GridKeypoints(model, sides[0].grid)  # one grid (checked above): shared by all trees
    seconds: dict[str, float] = {"preprocess": 0.0}
    for s in sides:
        seconds[f"matching:{s.name}"] = 0.0
        seconds[f"errors:{s.name}"] = 0.0
    views: list[tuple[int, int]] = []
    rows: list[list[tuple]] = [[] for _ in sides]
    no_features: list[int] = []
    seq = open_sequence(seq_dir, frames=frames)
    with seq:
        pipeline = SingleFramePipeline(paths[0], seq, config, model=model, n_jobs=n_jobs)
        todo = [f for f in seq.frames if f in gt]
        done = 0
        for f, images in seq.iter_frames():
            t = time.perf_counter()
            ff = pipeline.preprocessor.process(f, images)  # every frame: the pre-processor tracks the subject
            seconds["preprocess"] += time.perf_counter() - t
            if f not in gt:
                continue
            usable = [c for c, cf in enumerate(ff.cameras) if cf is not None] if ff.found else []
            if not usable:
                no_features.append(int(f))
            root, gt_kp = gt[f]
            feats = [ff.cameras[c] for c in usable]
            for ti, s in enumerate(sides):
                t = time.perf_counter()
                matches = s.matcher.match_cameras(
                    [cf.dt for cf in feats], [(0, 0, cf.dt.shape[1], cf.dt.shape[0]) for cf in feats], n_jobs=n_jobs
                )
                seconds[f"matching:{s.name}"] += time.perf_counter() - t
                t = time.perf_counter()
                for cf, m in zip(feats, matches, strict=True):
                    leaves = ranked_leaves(m)
                    err, off = leaf_pose_errors_cm(
                        model, s.grid, s.tree, leaves[:t_max], cf.camera, root, gt_kp, grid_keypoints=grid_kp
                    )
                    counts = top_n_counts(err, off, n, th)
                    rows[ti].append((*counts, leaves.size))
                seconds[f"errors:{s.name}"] += time.perf_counter() - t
            views.extend((int(f), c) for c in usable)
            done += 1
            if progress is not None:
                progress(done, len(todo), int(f))
    if not views:
        raise MvposeError(
            f"no frame of {seq_dir} (frames {frames or 'all'}) gave pre-processing features in any camera; "
            "check the sequence and the pre-processing settings"
        )
    v = len(views)

    def stack(i: int, shape, dtype) -> np.ndarray:
        return np.array([[r[i] for r in tree_rows] for tree_rows in rows], dtype=dtype).reshape(len(sides), v, *shape)

    seconds["comparison"] = time.perf_counter() - t_start
    return TreeComparison(
        trees=names,
        libraries=tuple(str(p) for p in paths),
        level_sizes=tuple(tuple(int(x) for x in s.tree.level_sizes) for s in sides),
        top_n=n,
        thresholds_cm=th,
        views=np.array(views, dtype=np.int64).reshape(v, 2),
        correct_per_view=stack(0, (th.size, n.size), np.int64),
        extracted_per_view=stack(1, (n.size,), np.int64),
        leaves_per_view=stack(2, (n.size,), np.int64),
        best_error_cm=stack(3, (n.size,), np.float64),
        matched_leaves=stack(4, (), np.int64),
        frames_without_features=tuple(no_features),
        matching=tuple(_survival_rule(s.matcher) for s in sides),
        seconds=seconds,
    )
