"""Part-part collision detection for filtering the pose grid (paper §3.4.1, Appendix A).

Two parts A and B collide in a pose when a surface sample of A lies inside B
(F_B < 1 - margin, F the inside-outside function of
:mod:`mvpose.body.superquadric`) or a sample of B lies inside A.  Sampling:
each part's surface is sampled once with :func:`collision_samples`
(equal-distance grid, default 1.5 cm), so two parts that overlap by less than
about one spacing can be missed; ``margin`` in [0, 1) makes the test more
lenient (parts must overlap more).  (A negative margin is refused: the
bounding-sphere and box rejections assume the solid F < 1.)

Cost per pose: a bounding-sphere test per pair, then, per pair that passes, a
box-and-sphere test per surface patch (about 6 x 6 samples) and F only for
samples inside B's bounding box.  The batch kernel runs over poses with
numba ``prange`` (each pose writes only its own output row).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mvpose.body import _collision_kernels as _k
from mvpose.body.superquadric import bounding_radius, check_params_table
from mvpose.body.surface_sampling import sample_surface


@dataclass(frozen=True)
class CollisionSamples:
    """Precomputed surface samples of P parts, grouped in patches (local frames, m).

    sq_params (P, 7); radius (P,) bounding radii; box (P, 3) local half-extents
    (a1 (1+|tx|), a2 (1+|ty|), a3); points (S, 3) samples of all parts;
    patch_centre (Q, 3), patch_radius (Q,) bounding sphere of each patch;
    patch_start (Q+1,) sample ranges of the patches; part_patch (P+1,) patch
    ranges of the parts; spacing (m).
    """

    sq_params: np.ndarray
    radius: np.ndarray
    box: np.ndarray
    points: np.ndarray
    patch_centre: np.ndarray
    patch_radius: np.ndarray
    patch_start: np.ndarray
    part_patch: np.ndarray
    spacing: float

    def part_points(self, p: int) -> np.ndarray:
        """(S_p, 3) surface samples of part p in its local frame."""
        lo = self.patch_start[self.part_patch[p]]
        hi = self.patch_start[self.part_patch[p + 1]]
        return self.points[lo:hi]


def collision_samples(sq_params, spacing: float = 0.015, patch: int = 6) -> CollisionSamples:
    """Sample every part's surface once (equal-distance, ``spacing`` m) for collision tests.

    The (nu, nv) grid of each part is cut into ``patch`` x ``patch`` blocks;
    the duplicated pole points are kept once.
    """
    table = check_params_table(sq_params)
    if not (np.isfinite(spacing) and spacing > 0.0):
        raise ValueError(f"spacing (m) must be a positive number, got {spacing}")
    if int(patch) < 1:
        raise ValueError(f"patch (grid points per patch side) must be >= 1, got {patch}")
    patch = int(patch)
    pts, centres, radii, starts, part_patch = [], [], [], [0], [0]
    for p in range(table.shape[0]):
        grid = sample_surface(table[p], spacing)
        nu, nv = grid.shape
        keep = np.ones((nu, nv), dtype=bool)
        keep[[0, nu - 1], 1:] = False  # the nv pole points coincide: keep one
        for i0 in range(0, nu, patch):
            for j0 in range(0, nv, patch):
                sel = keep[i0 : i0 + patch, j0 : j0 + patch]
                if not sel.any():
                    continue
                block_pts = grid.points[i0 : i0 + patch, j0 : j0 + patch][sel]
                c = block_pts.mean(axis=0)
                pts.append(block_pts)
                centres.append(c)
                radii.append(float(np.max(np.linalg.norm(block_pts - c, axis=1))))
                starts.append(starts[-1] + block_pts.shape[0])
        part_patch.append(len(centres))
    radius = np.array([bounding_radius(row) for row in table])
    box = np.stack(
        [
            table[:, 0] * (1 + np.abs(table[:, 5])),
            table[:, 1] * (1 + np.abs(table[:, 6])),
            table[:, 2],
        ],
        1,
    )
    return CollisionSamples(
        sq_params=table.copy(),
        radius=radius,
        box=np.ascontiguousarray(box),
        points=np.ascontiguousarray(np.concatenate(pts, axis=0)),
        patch_centre=np.ascontiguousarray(np.array(centres)),
        patch_radius=np.array(radii),
        patch_start=np.array(starts, dtype=np.int64),
        part_patch=np.array(part_patch, dtype=np.int64),
        spacing=float(spacing),
    )


def non_adjacent_pairs(parent: Sequence[int], exclude: Sequence[tuple[int, int]] = ()) -> np.ndarray:
    """(K, 2) int64 pairs (i < j) of parts that are not parent and child, minus ``exclude``.

    ``parent[p]`` is the parent part of p (-1 for the root), e.g.
    ``mvpose.body.body_model.PARENT``.
    """
    par = [int(x) for x in parent]
    skip = {tuple(sorted((int(a), int(b)))) for a, b in exclude}
    out = [
        (i, j)
        for i in range(len(par))
        for j in range(i + 1, len(par))
        if par[j] != i and par[i] != j and (i, j) not in skip
    ]
    return np.array(out, dtype=np.int64).reshape(-1, 2)


def _prepare(sq_params, transforms, pairs, surface_samples, margin, spacing):
    table = check_params_table(sq_params)
    if surface_samples is None:
        surface_samples = collision_samples(table, spacing=spacing)
    elif not isinstance(surface_samples, CollisionSamples):
        raise ValueError("surface_samples must be a CollisionSamples from collision_samples(sq_params)")
    elif surface_samples.sq_params.shape != table.shape or not np.array_equal(surface_samples.sq_params, table):
        raise ValueError(
            "surface_samples were built for other sq_params; rebuild them with collision_samples(sq_params)"
        )
    P = table.shape[0]
    tr = np.ascontiguousarray(transforms, dtype=np.float64)
    single = tr.ndim == 3
    if single:
        tr = tr[None]
    if tr.ndim != 4 or tr.shape[1:] != (P, 4, 4):
        raise ValueError(f"transforms must have shape (N, {P}, 4, 4) or ({P}, 4, 4), got {np.shape(transforms)}")
    if not np.all(np.isfinite(tr)):
        raise ValueError("transforms must be finite")
    rot = tr[..., :3, :3]
    err = np.abs(np.einsum("...ji,...jk->...ik", rot, rot) - np.eye(3))
    if err.size and float(err.max()) > 1e-6:
        raise ValueError("transforms must be rigid: the 3x3 blocks must be rotations (R^T R = I within 1e-6)")
    pr = np.ascontiguousarray(pairs, dtype=np.int64)
    if pr.ndim != 2 or pr.shape[1] != 2:
        raise ValueError(f"pairs must have shape (K, 2), got {np.shape(pairs)}")
    if pr.size and (pr.min() < 0 or pr.max() >= P or np.any(pr[:, 0] == pr[:, 1])):
        raise ValueError(f"pairs must hold two different part indices in [0, {P}), got {pr.tolist()}")
    if not (np.isfinite(margin) and 0.0 <= margin < 1.0):
        raise ValueError(f"margin must be in [0, 1) (F_B < 1 - margin counts as inside), got {margin}")
    s = surface_samples
    args = (
        s.sq_params,
        s.radius,
        s.box,
        s.points,
        s.patch_centre,
        s.patch_radius,
        s.patch_start,
        s.part_patch,
    )
    return args, tr, pr, single


def pairs_collide(
    sq_params,
    transforms,
    pairs,
    surface_samples: CollisionSamples | None = None,
    margin: float = 0.0,
    spacing: float = 0.015,
) -> np.ndarray:
    """Per-pair collisions: (N, K) bool, True where parts pairs[k] intersect in pose n.

    ``transforms`` (N, P, 4, 4) local -> world per pose (from forward
    kinematics; (P, 4, 4) gives a (K,) result).  ``surface_samples`` from
    :func:`collision_samples` (built with ``spacing`` when None - pass it
    in when calling repeatedly).
    """
    args, tr, pr, single = _prepare(sq_params, transforms, pairs, surface_samples, margin, spacing)
    out = np.zeros((tr.shape[0], pr.shape[0]), dtype=np.bool_)
    if tr.shape[0] and pr.shape[0]:
        _k.pairs_collide_kernel(*args, tr, pr, 1.0 - float(margin), out)
    return out[0] if single else out


def parts_collide(
    sq_params,
    transforms,
    pairs,
    surface_samples: CollisionSamples | None = None,
    margin: float = 0.0,
    spacing: float = 0.015,
) -> np.ndarray:
    """(N,) bool: True where any pair in ``pairs`` (K, 2) collides; see :func:`pairs_collide`."""
    args, tr, pr, single = _prepare(sq_params, transforms, pairs, surface_samples, margin, spacing)
    out = np.zeros(tr.shape[0], dtype=np.bool_)
    if tr.shape[0] and pr.shape[0]:
        _k.any_collide_kernel(*args, tr, pr, 1.0 - float(margin), out)
    return bool(out[0]) if single else out
