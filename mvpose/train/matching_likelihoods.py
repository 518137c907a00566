"""Tree-level matching likelihoods of eq. 5 (§3.4.3, Gavrila 2007), learned from labelled images.

A labelled image (:class:`MatchingSample`) is a distance transform at the
library scale, the region of interest searched, the ground-truth root pixel
and the correct leaf: ``leaf_of_pose[grid.nearest(camera-relative pose)]``
(:func:`correct_leaf`).  The correct leaf and its ancestors form the
*optimal path*; its locations follow the traversal of
:class:`mvpose.estimate.hierarchical_matching.HierarchicalMatcher`: at
level 1 the grid γ_1 location with the smallest O_1 of the level-1 ancestor
within γ_1/2 of the true anchor, at level l the best of the parent
location's shifts on γ_l.  Observations (uni-directional chamfer, px):

* s+ (level 1) and s+s+ (l > 1): the optimal node at its optimal location;
* s- (level 1): every other level-1 node and grid location over the ROI;
* s-s+: every other child candidate (node, shift) of the optimal parent;
* s-s-: the child candidates of the ``n_negative_parents`` best-matching
  non-optimal candidates of the level above (those a traversal expands).

Densities are histograms of ``n_bins`` bins of ``bin_width_px`` (the last
bin takes everything beyond), smoothed by a Gaussian of ``smooth_bins``
bins and floored at ``floor`` times the mean density, normalised to
integrate to 1.  The densities of correct matches (s+, s+s+) are made
non-increasing left of their mode: the training images never reach a
distance of 0 (perspective, pose noise, clutter), and a smaller distance
must not count as weaker evidence of a correct match.  For l > 1 they are conditional on the parent's
observation, p(O_l | O_{l-1}, transition) as eq. 5 writes them: a 2-D
histogram [bin of O_{l-1}, bin of O_l], smoothed, each row shrunk towards
the marginal with ``shrink`` pseudo-counts and normalised.  Priors from
counts: p(s_1+) = n(s+) / n(level-1 candidates), p(s_l+ | s_{l-1}+) =
n(s+s+) / (n(s+s+) + n(s-s+)).

Thresholds: ``tau_trained[l]`` is the ``survival_quantile / L`` quantile of
the optimal paths' posteriors at level l, so that (union bound) at least
1 - survival_quantile of the training paths survive every level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose.estimate.hierarchical_matching import HierarchicalMatcher
from mvpose.models.matching_likelihoods import MatchingLikelihoods


@dataclass(frozen=True)
class MatchingSample:
    """One labelled image: ``dt`` (H, W) float32 px at library scale, ``roi`` (x0, y0, x1, y1),
    ``root_xy`` (2,) true root pixel, ``leaf`` the correct leaf node."""

    dt: np.ndarray
    roi: tuple[int, int, int, int]
    root_xy: np.ndarray
    leaf: int


def correct_leaf(tree, grid, rel_pose) -> np.ndarray:
    """(N,) correct leaf node of camera-relative poses (N, 13): leaf_of_pose[grid.nearest(rel_pose)]."""
    return np.asarray(tree.leaf_of_pose)[grid.nearest(rel_pose)]


def ancestors(tree, leaf: int) -> np.ndarray:
    """(L,) nodes of the path from level 1 to ``leaf``."""
    path = [int(leaf)]
    while tree.parent[path[-1]] >= 0:
        path.append(int(tree.parent[path[-1]]))
    return np.array(path[::-1], dtype=np.int64)


@dataclass
class _Observations:
    """Per level: lists of observation arrays (and parent observations for l > 1)."""

    n_levels: int

    def __post_init__(self) -> None:
        L = self.n_levels
        self.pos = [[] for _ in range(L)]  # (parent O, O) pairs for l > 1; O only at level 1
        self.mp = [[] for _ in range(L)]
        self.mm = [[] for _ in range(L)]
        self.n_level1 = 0
        self.paths: list[np.ndarray] = []


def _collect(matcher: HierarchicalMatcher, s: MatchingSample, acc: _Observations, n_neg: int) -> bool:
    tree = matcher.tree
    L = tree.n_levels
    path = ancestors(tree, s.leaf)
    if path.size != L:
        raise ValueError(f"leaf {s.leaf} is not a leaf of the {L}-level tree")
    dt = np.ascontiguousarray(s.dt, dtype=np.float32)
    anchor = np.asarray(s.root_xy, dtype=np.float64) - matcher.root_frac
    nodes, xs, ys = matcher.level1_candidates(s.roi)
    obs = matcher.chamfer(dt, nodes, xs, ys)
    half = matcher.grid_px[0] / 2.0
    near = (nodes == path[0]) & (np.abs(xs - anchor[0]) <= half) & (np.abs(ys - anchor[1]) <= half)
    if not near.any():
        return False
    cand = np.flatnonzero(near)
    best = int(cand[np.argmin(obs[cand])])
    neg = np.ones(obs.size, dtype=bool)
    neg[best] = False
    acc.pos[0].append(np.array([[np.nan, obs[best]]]))
    acc.mp[0].append(np.stack([np.full(neg.sum(), np.nan), obs[neg]], axis=1))
    acc.n_level1 += obs.size
    path_obs = [obs[best]]
    for level in range(1, L):
        others = np.flatnonzero(neg)
        others = others[np.argsort(obs[others], kind="stable")[:n_neg]]
        par = np.concatenate([[best], others])
        cn, cx, cy, cp = matcher.children_of(level, nodes[par], xs[par], ys[par])
        co = matcher.chamfer(dt, cn, cx, cy)
        parent_obs = obs[par][cp]
        from_opt = cp == 0
        opt = np.flatnonzero(from_opt & (cn == path[level]))
        nb = int(opt[np.argmin(co[opt])])
        is_mp = from_opt.copy()
        is_mp[nb] = False
        acc.pos[level].append(np.array([[parent_obs[nb], co[nb]]]))
        acc.mp[level].append(np.stack([parent_obs[is_mp], co[is_mp]], axis=1))
        acc.mm[level].append(np.stack([parent_obs[~from_opt], co[~from_opt]], axis=1))
        path_obs.append(co[nb])
        nodes, xs, ys, obs, best = cn, cx, cy, co, nb
        neg = np.ones(obs.size, dtype=bool)
        neg[best] = False
    acc.paths.append(np.array(path_obs))
    return True


def _smooth(a: np.ndarray, sigma_bins: float, axis: int) -> np.ndarray:
    if sigma_bins <= 0:
        return a
    r = int(np.ceil(3 * sigma_bins))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma_bins) ** 2)
    k /= k.sum()
    pad = [(0, 0)] * a.ndim
    pad[axis] = (r, r)
    p = np.pad(a, pad, mode="edge")
    return np.apply_along_axis(lambda v: np.convolve(v, k, mode="valid"), axis, p)


def _bins(o: np.ndarray, width: float, n_bins: int) -> np.ndarray:
    return np.minimum((np.maximum(o, 0.0) / width).astype(np.int64), n_bins - 1)


def _density_1d(o: np.ndarray, width: float, n_bins: int, sigma: float, floor: float) -> np.ndarray:
    h = np.bincount(_bins(o, width, n_bins), minlength=n_bins).astype(np.float64)
    h = _smooth(h, sigma, 0)
    h = h / max(h.sum(), 1e-300)
    h = np.maximum(h, floor / n_bins)
    return h / (h.sum() * width)


def _monotone_head(d: np.ndarray, width: float) -> np.ndarray:
    """Raise the bins left of each row's mode to the mode (a smaller distance is never weaker evidence
    of a correct match), renormalised; rows along the last axis."""
    d = np.array(d, dtype=np.float64)
    flat = d.reshape(-1, d.shape[-1])
    for row in flat:
        m = int(np.argmax(row))
        row[:m] = row[m]
    flat /= flat.sum(axis=1, keepdims=True) * width
    return flat.reshape(d.shape)


def _density_2d(pairs: np.ndarray, width, n_bins, sigma, floor, shrink) -> np.ndarray:
    """[bin of O_{l-1}, bin of O_l] conditional densities p(O_l | O_{l-1}) (rows integrate to 1)."""
    marg = _density_1d(pairs[:, 1], width, n_bins, sigma, floor) * width  # probabilities per bin
    h = np.zeros((n_bins, n_bins))
    np.add.at(h, (_bins(pairs[:, 0], width, n_bins), _bins(pairs[:, 1], width, n_bins)), 1.0)
    h = _smooth(_smooth(h, sigma, 0), sigma, 1)
    rows = h.sum(axis=1, keepdims=True)
    p = (h + shrink * marg[None, :]) / (rows + shrink)
    p = np.maximum(p, floor / n_bins)
    return p / (p.sum(axis=1, keepdims=True) * width)


def path_posteriors(matcher: HierarchicalMatcher, path_obs: np.ndarray) -> np.ndarray:
    """(S, L) posteriors of eq. 5 along optimal paths with observations (S, L) px."""
    po = np.atleast_2d(np.asarray(path_obs, dtype=np.float64))
    out = np.empty_like(po)
    out[:, 0] = matcher.posterior(1, po[:, 0])
    for level in range(2, po.shape[1] + 1):
        out[:, level - 1] = matcher.posterior(level, po[:, level - 1], po[:, level - 2], out[:, level - 2])
    return out


def train_matching_likelihoods(
    matcher: HierarchicalMatcher,
    samples,
    *,
    n_bins: int = 48,
    bin_width_px: float = 0.25,
    smooth_bins: float = 1.0,
    floor: float = 1e-3,
    shrink: float = 20.0,
    n_negative_parents: int = 64,
    survival_quantile: float = 0.01,
) -> tuple[MatchingLikelihoods, dict]:
    """Learn :class:`MatchingLikelihoods` from labelled images; returns it and a report dict.

    ``matcher`` supplies the tree, the grids γ_l and the chamfer kernel (its
    likelihoods are ignored).  The report holds the counts, the number of
    samples used (a sample whose true anchor lies outside the ROI grid is
    skipped), the optimal paths' observations and posteriors, and τ_trained.
    """
    L = matcher.tree.n_levels
    acc = _Observations(L)
    used = given = 0
    for s in samples:
        given += 1
        used += _collect(matcher, s, acc, int(n_negative_parents))
    if used == 0:
        raise ValueError("no training sample has its true root inside its ROI; check the samples' roi and root_xy")
    cat = [[np.concatenate(lst) if lst else np.zeros((0, 2)) for lst in group] for group in (acc.pos, acc.mp, acc.mm)]
    pos, mp, mm = cat
    d = dict(width=bin_width_px, n_bins=n_bins, sigma=smooth_bins, floor=floor)
    level1_pos = _monotone_head(_density_1d(pos[0][:, 1], **d), bin_width_px)
    level1_neg = _density_1d(mp[0][:, 1], **d)
    shape = (max(L - 1, 0), n_bins, n_bins)
    tpp, tmp_, tmm = np.empty(shape), np.empty(shape), np.empty(shape)
    q = np.empty(L)
    q[0] = pos[0].shape[0] / acc.n_level1
    for level in range(1, L):
        tpp[level - 1] = _monotone_head(_density_2d(pos[level], shrink=shrink, **d), bin_width_px)
        tmp_[level - 1] = _density_2d(mp[level], shrink=shrink, **d)
        tmm[level - 1] = _density_2d(mm[level], shrink=shrink, **d) if mm[level].size else tmp_[level - 1]
        q[level] = pos[level].shape[0] / (pos[level].shape[0] + mp[level].shape[0])
    counts = np.array([[pos[k].shape[0], mp[k].shape[0], mm[k].shape[0]] for k in range(L)], dtype=np.float64)
    model = MatchingLikelihoods(
        bin_width_px, level1_pos, level1_neg, tpp, tmp_, tmm, q[0], q, np.zeros(L), counts, survival_quantile
    )
    trained = matcher.with_likelihoods(model)
    paths = np.stack(acc.paths)
    post = path_posteriors(trained, paths)
    tau = np.quantile(post, survival_quantile / L, axis=0, method="lower")
    model = MatchingLikelihoods(
        bin_width_px, level1_pos, level1_neg, tpp, tmp_, tmm, q[0], q, tau, counts, survival_quantile, post
    )
    neg_mean = [float(np.mean(np.concatenate([mp[k][:, 1], mm[k][:, 1]]))) for k in range(L)]
    report = {
        "samples_used": used,
        "samples_given": given,
        "counts": counts.astype(int).tolist(),
        "optimal_path_obs": paths,
        "optimal_path_posterior": post,
        "mean_optimal_obs_px": paths.mean(axis=0).tolist(),
        "mean_off_path_obs_px": neg_mean,
        "tau_trained": tau.tolist(),
    }
    return model, report


# -- labelled images from simulated cameras -----------------------------------------
def look_at_camera(name: str, centre, target, size=(640, 480), focal_px: float = 800.0):
    """Undistorted pinhole camera at ``centre`` (m) looking at ``target`` (m), world +Z up."""
    from mvpose.cameras.pinhole import PinholeCamera

    c = np.asarray(centre, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R = np.vstack([x, np.cross(z, x), z])
    w, h = size
    K = np.array([[focal_px, 0.0, (w - 1) / 2.0], [0.0, focal_px, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
    return PinholeCamera(name, (w, h), K, np.zeros(5), R, -R @ c)


def library_scale_view(mesh, model, pose, root, camera, scale_px_per_m: float, half_px: int, *, clutter=0, rng=None):
    """Silhouette of ``pose`` (13,) at ``root`` (3,) in ``camera``, at the library scale, cropped around the root.

    The camera is rescaled by :func:`library_scale_factor` (so the image is
    at ``scale_px_per_m`` near the root), the silhouette rendered, a
    (2 half_px + 1)^2 window centred on the root pixel cut out, its contour
    edges plus ``clutter`` random straight edge fragments (3-15 px) drawn,
    and the distance transform taken.  Returns (dt float32, root_xy (2,) in
    the window, mask uint8).
    """
    import cv2

    from mvpose.body.kinematics import forward_kinematics
    from mvpose.estimate.camera_relative import library_scale_factor, root_pixel
    from mvpose.render.edges import distance_transform, silhouette_edges
    from mvpose.render.rasterize import render_silhouette

    root = np.asarray(root, dtype=np.float64).reshape(3)
    cam = camera.scaled(float(library_scale_factor(camera, root, scale_px_per_m)[0]))
    fk = forward_kinematics(model, np.asarray(pose, dtype=np.float64).reshape(1, 13), root[None])
    mask = render_silhouette(mesh, fk.part_transforms[0], cam).mask
    rp = root_pixel(cam, root)[0]
    x0, y0 = round(rp[0]) - half_px, round(rp[1]) - half_px
    n = 2 * half_px + 1
    crop = np.zeros((n, n), dtype=np.uint8)
    h, w = mask.shape
    sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x0 + n, w), min(y0 + n, h)
    if sx1 > sx0 and sy1 > sy0:
        crop[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = mask[sy0:sy1, sx0:sx1]
    edges = silhouette_edges(crop)
    if clutter:
        rng = np.random.default_rng(0) if rng is None else rng
        for _ in range(int(clutter)):
            a = rng.uniform(0, n, 2)
            ang = rng.uniform(0, np.pi)
            b = a + rng.uniform(3, 15) * np.array([np.cos(ang), np.sin(ang)])
            cv2.line(edges, tuple(int(v) for v in a), tuple(int(v) for v in b), 255, 1)
    return distance_transform(edges), rp - np.array([x0, y0]), crop


def simulated_samples(
    tree,
    grid,
    model,
    scale_px_per_m: float,
    elevation_deg: float,
    n: int,
    rng,
    *,
    half_px: int = 60,
    roi_half_px: int = 10,
    clutter: int = 20,
    angle_noise_rad: float = 0.03,
    distance_m=(4.0, 7.0),
) -> tuple[list[MatchingSample], np.ndarray]:
    """``n`` labelled images of random grid poses (plus angle noise) seen by random cameras.

    Camera: random azimuth, ``distance_m`` from the root, elevation
    ``elevation_deg`` ± 3°, 640x480, f = 800 px.  ROI = the true anchor ±
    ``roi_half_px`` (what a blob detector would give).  Returns the samples
    and the (n, 13) world poses.
    """
    from mvpose.estimate.camera_relative import camera_relative_pose, world_pose_from_relative
    from mvpose.render.body_mesh import BodyMesh

    mesh = BodyMesh.from_model(model, 8, 12)
    ids = rng.integers(0, grid.n_poses, n)
    rel = grid.poses(ids) + rng.normal(0.0, angle_noise_rad, (n, 13))
    out, world = [], np.empty((n, 13))
    for i in range(n):
        root = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), 1.2])
        az = rng.uniform(-np.pi, np.pi)
        el = np.radians(elevation_deg + rng.uniform(-3, 3))
        d = rng.uniform(*distance_m)
        centre = root + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        cam = look_at_camera(f"sim{i}", centre, root)
        world[i] = world_pose_from_relative(rel[i], root, cam)[0]
        dt, root_xy, _ = library_scale_view(mesh, model, world[i], root, cam, scale_px_per_m, half_px,
                                            clutter=clutter, rng=rng)  # fmt: skip
        leaf = int(correct_leaf(tree, grid, camera_relative_pose(world[i], root, cam))[0])
        c = np.round(root_xy).astype(int)
        roi = (c[0] - roi_half_px, c[1] - roi_half_px, c[0] + roi_half_px, c[1] + roi_half_px)
        out.append(MatchingSample(dt, roi, root_xy, leaf))
    return out, world


__all__ = [
    "MatchingSample",
    "ancestors",
    "correct_leaf",
    "library_scale_view",
    "look_at_camera",
    "path_posteriors",
    "simulated_samples",
    "train_matching_likelihoods",
]
