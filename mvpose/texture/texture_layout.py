"""Per-part texel grids of the texture maps (§3.8, Appendix A.6): surface points and normals, part-local.

A body part's texture map is an R_b x R_b image over the parameters (u, v) of
its superquadric (eq. 1): row i runs along the latitude u, column j along the
longitude v.  The texel centres are spaced at equal arc length (the
Pilu–Fisher sampling of :func:`mvpose.body.surface_sampling.equal_distance_angles`:
2 R_b intervals pole to pole, texel centres at the odd ones), so every texel
covers about the same stretch of the meridian and of the widest cross-section.

Orientation, chosen so that a map reads like a picture of the part:

* row 0 is the +z end of the part's local frame (u near +π/2): the top of
  the torso, neck and head, the shoulder end of the upper arms, the elbow
  end of the lower arms, the wrist end of the hands; the last row is the
  other end;
* column 0 starts at v = −π (the part's local −x, its back for the torso and
  head) and v increases to the right through −y, +x (the front, at the
  centre column) and +y.

Texels of all parts are stored flat, part after part in the order of
``PART_NAMES``, each part row-major: texel k of part b is at
``offsets[b] + i * R_b + j``.

For the ray test of the acquisition (§3.8: no samples where another part
occludes), each part carries inner and outer bounds (:func:`occlusion_bounds`):
two ellipsoids with its own semi-axes (a1, a2, a3) scaled by the minimum and
maximum ellipsoidal radius sqrt((x/a1)² + (y/a2)² + (z/a3)²) over a dense
surface sample (a superquadric with |t| < 1 is star-shaped about its centre,
so the inner one lies inside and the outer one contains it), its bounding
box and an inscribed box, and the superset cones of the rim test
(:func:`mvpose.render._rim_kernels.superset_cones`, exact: the part's
interior lies inside them).  A ray that misses the outer bounds misses the
part, one through an inner bound hits it; only the rays in between need the
exact test on the inside-outside function, and of those the ones that miss
the cones are answered without it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mvpose.body.body_model import PART_NAMES
from mvpose.body.superquadric import bounding_radius, check_params, surface_normals, surface_points
from mvpose.body.surface_sampling import equal_distance_angles
from mvpose.errors import MvposeError

#: Texture map resolution R_b (texels per side) of each part, Appendix A.6.
DEFAULT_RESOLUTIONS: dict[str, int] = {
    "torso": 32,
    "neck": 8,
    "head": 16,
    "l_upper_arm": 16,
    "l_lower_arm": 16,
    "l_hand": 8,
    "r_upper_arm": 16,
    "r_lower_arm": 16,
    "r_hand": 8,
}
#: Names that set both sides at once in ``resolutions``.
RESOLUTION_ALIASES: dict[str, tuple[str, ...]] = {
    "upper_arm": ("l_upper_arm", "r_upper_arm"),
    "lower_arm": ("l_lower_arm", "r_lower_arm"),
    "hand": ("l_hand", "r_hand"),
}
#: Relative widening of the inner / outer ellipsoid scales (covers the step of the dense surface sample).
ELLIPSOID_MARGIN = 0.02
#: Largest texture map side accepted (texels).
MAX_RESOLUTION = 512


def resolve_resolutions(resolutions: Mapping[str, int] | None, part_names=PART_NAMES) -> np.ndarray:
    """(P,) int64 map sides R_b: the defaults of Appendix A.6 overridden by ``resolutions``.

    Keys are part names (``PART_NAMES``) or the aliases ``upper_arm``, ``lower_arm``, ``hand`` (both sides);
    a part name given explicitly wins over its alias.
    """
    res = {name: DEFAULT_RESOLUTIONS.get(name, 16) for name in part_names}
    if resolutions is None:
        return np.array([res[n] for n in part_names], dtype=np.int64)
    explicit: dict[str, int] = {}
    for key, value in dict(resolutions).items():
        try:
            side = int(value)
        except (TypeError, ValueError):
            raise MvposeError(
                f"texture resolution of {key!r} must be a whole number of texels, got {value!r}"
            ) from None
        if side != value or not 1 <= side <= MAX_RESOLUTION:
            raise MvposeError(
                f"texture resolution of {key!r} must be a whole number in [1, {MAX_RESOLUTION}] texels, got {value!r}"
            )
        if key in RESOLUTION_ALIASES:
            for name in RESOLUTION_ALIASES[key]:
                res[name] = side
        elif key in res:
            explicit[key] = side
        else:
            allowed = ", ".join([*part_names, *RESOLUTION_ALIASES])
            raise MvposeError(f"unknown body part {key!r} in texture resolutions; use one of: {allowed}")
    res.update(explicit)
    return np.array([res[n] for n in part_names], dtype=np.int64)


def texel_angles(params, resolution: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Texel-centre and edge angles of one part's map (radians), ascending.

    Returns (u_centres (R,), u_edges (R+1,) from −π/2 to π/2, v_centres (R,),
    v_edges (R+1,) from −π to π): equal arc-length spacing (Pilu–Fisher).
    Row i of the map has latitude ``u_centres[R - 1 - i]`` (row 0 at +z).
    """
    p = check_params(params)
    r = int(resolution)
    if r < 1:
        raise MvposeError(f"texture resolution must be >= 1 texel, got {resolution}")
    if r == 1:
        return np.zeros(1), np.array([-math.pi / 2, math.pi / 2]), np.zeros(1), np.array([-math.pi, math.pi])
    u_all, v_all = equal_distance_angles(p, 2 * r, 2 * r)
    v_all = np.append(v_all, math.pi)
    return u_all[1::2].copy(), u_all[0::2].copy(), v_all[1::2].copy(), v_all[0::2].copy()


def _box_surface(half: np.ndarray, n: int = 9) -> np.ndarray:
    """Points on the surface of the centred box of half-extents ``half`` (3,): an n x n grid on each face."""
    g = np.linspace(-1.0, 1.0, n)
    a, b = (x.ravel() for x in np.meshgrid(g, g, indexing="ij"))
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            f = np.empty((a.size, 3))
            others = [i for i in range(3) if i != axis]
            f[:, axis] = sign
            f[:, others[0]] = a
            f[:, others[1]] = b
            faces.append(f)
    return np.concatenate(faces) * half


def occlusion_bounds(params) -> np.ndarray:
    """(14,) bounds of one part for the ray test: s_in, s_out, radius (m), outer box (3,), inner box (3,) (m),
    superset cones (5,).

    s_in / s_out : scales of the inner / outer ellipsoid (semi-axes a1, a2, a3 times the scale); the
    outer box holds the largest |x|, |y|, |z| of the surface; the inner box, of the aspect of the part's
    narrowest cross-section, is the largest whose surface lies inside (F < 1) — all from a dense surface
    sample, tightened or widened by :data:`ELLIPSOID_MARGIN`.  The cones are those of
    :func:`mvpose.render._rim_kernels.superset_cones` (1 / a1², 1 / a2², c, τ+ / a3, τ− / a3; zeros: none),
    which hold the part's interior by construction, not by sampling.  Results are cached per parameter row.
    """
    return np.array(_occlusion_bounds(check_params(params)))


@functools.lru_cache(maxsize=256)
def _occlusion_bounds(params: tuple[float, ...]) -> tuple[float, ...]:
    from mvpose.body.superquadric import inside_outside
    from mvpose.render._rim_kernels import superset_cones

    p = np.asarray(params, dtype=np.float64)
    a1, a2, a3, _e1, _e2, tx, ty = p
    u = np.linspace(-math.pi / 2, math.pi / 2, 241)
    v = np.linspace(-math.pi, math.pi, 481)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    pts = surface_points(p, uu.ravel(), vv.ravel())
    rad = np.sqrt((pts[:, 0] / a1) ** 2 + (pts[:, 1] / a2) ** 2 + (pts[:, 2] / a3) ** 2)
    s_in = float(rad.min()) * (1.0 - ELLIPSOID_MARGIN)
    s_out = float(rad.max()) * (1.0 + ELLIPSOID_MARGIN)
    outer = np.abs(pts).max(axis=0) * (1.0 + ELLIPSOID_MARGIN)
    aspect = np.array([a1 * (1.0 - abs(tx)), a2 * (1.0 - abs(ty)), a3])
    lo, hi = 0.0, 1.0
    for _ in range(40):
        k = 0.5 * (lo + hi)
        if np.all(inside_outside(p, _box_surface(k * aspect)) < 1.0):
            lo = k
        else:
            hi = k
    inner = lo * (1.0 - ELLIPSOID_MARGIN) * aspect
    cone = np.empty((1, 5))
    superset_cones(p[None, :], cone)
    return (
        s_in,
        s_out,
        bounding_radius(p),
        *(float(x) for x in outer),
        *(float(x) for x in inner),
        *(float(x) for x in cone[0]),
    )


@dataclass(frozen=True, eq=False)
class TextureLayout:
    """The texels of all texture maps of one body model (read-only contiguous arrays).

    part_names : (P,) part names; resolutions : (P,) int64 R_b; offsets : (P+1,) int64 first texel of each part.
    part, row, col : (T,) int64 part index, map row and column of every texel.
    u, v : (T,) float64 superquadric angles (rad) of the texel centres.
    points, normals : (T, 3) float64 surface points (m) and unit outward normals, part-local frame.
    u_edges, v_edges : per part (R_b+1,) ascending edge angles (rad) of the rows (bottom up) and columns.
    sq_params : (P, 7) the superquadrics the layout was made for.
    bounds : (P, 14) occlusion bounds of each part (:func:`occlusion_bounds`).
    """

    part_names: tuple[str, ...]
    resolutions: np.ndarray
    offsets: np.ndarray
    part: np.ndarray
    row: np.ndarray
    col: np.ndarray
    u: np.ndarray
    v: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    u_edges: tuple[np.ndarray, ...]
    v_edges: tuple[np.ndarray, ...]
    sq_params: np.ndarray
    bounds: np.ndarray

    @property
    def n_parts(self) -> int:
        return len(self.part_names)

    @property
    def n_texels(self) -> int:
        return int(self.part.shape[0])

    def part_index(self, name: str) -> int:
        """Index of part ``name`` (raises MvposeError naming the valid ones)."""
        if name not in self.part_names:
            raise MvposeError(f"unknown body part {name!r}; the parts are {', '.join(self.part_names)}")
        return self.part_names.index(name)

    def part_slice(self, b: int) -> slice:
        """Slice of part ``b``'s texels in the flat arrays."""
        return slice(int(self.offsets[b]), int(self.offsets[b + 1]))

    def to_maps(self, values) -> dict[str, np.ndarray]:
        """Flat per-texel values (T, ...) -> {part name: (R_b, R_b, ...)} (copies)."""
        vals = np.asarray(values)
        if vals.shape[:1] != (self.n_texels,):
            raise MvposeError(f"expected one value per texel ({self.n_texels},...), got shape {vals.shape}")
        out = {}
        for b, name in enumerate(self.part_names):
            r = int(self.resolutions[b])
            out[name] = vals[self.part_slice(b)].reshape(r, r, *vals.shape[1:]).copy()
        return out

    def from_maps(self, maps: Mapping[str, np.ndarray], trailing: tuple[int, ...] = ()) -> np.ndarray:
        """{part name: (R_b, R_b, *trailing)} -> flat (T, *trailing) float64 (inverse of :meth:`to_maps`)."""
        out = np.empty((self.n_texels, *trailing), dtype=np.float64)
        for b, name in enumerate(self.part_names):
            r = int(self.resolutions[b])
            if name not in maps:
                raise MvposeError(f"texture maps lack part {name!r}")
            m = np.asarray(maps[name], dtype=np.float64)
            if m.shape != (r, r, *trailing):
                raise MvposeError(f"texture map of {name!r} must have shape {(r, r, *trailing)}, got {m.shape}")
            out[self.part_slice(b)] = m.reshape(r * r, *trailing)
        return out

    def subset(self, stride: int) -> np.ndarray:
        """(M,) int64 texel indices of every ``stride``-th row and column of each map (all when stride = 1).

        Rows and columns ``stride // 2, stride // 2 + stride, ...`` are kept (centred in each block); a map
        smaller than ``stride`` keeps its centre texel.
        """
        s = int(stride)
        if s < 1:
            raise MvposeError(f"texel stride must be >= 1, got {stride}")
        if s == 1:
            return np.arange(self.n_texels, dtype=np.int64)
        r = self.resolutions[self.part]
        off = np.minimum(s // 2, (r - 1) // 2)
        keep = ((self.row - off) % s == 0) & ((self.col - off) % s == 0) & (self.row >= off) & (self.col >= off)
        return np.ascontiguousarray(np.nonzero(keep)[0], dtype=np.int64)

    def texel_of_local_points(self, b: int, points) -> np.ndarray:
        """Flat texel index (M,) of part-local points (M, 3) (m) of part ``b``, by their superquadric angles.

        A point off the surface (e.g. on a tessellated mesh) is first moved onto it along the ray from the
        part's centre: F is homogeneous of degree 2 / e1 without taper, so p / F(p)^(e1/2) lies on the
        surface (a few iterations absorb the taper).  The angles then invert eq. 1: sin u = spow(z / a3, 1 / e1)
        and, after undoing the taper, v = atan2(spow(y' / a2, 1 / e2), spow(x' / a1, 1 / e2)).
        """
        from mvpose.body.superquadric import inside_outside

        a1, a2, a3, e1, e2, tx, ty = (float(x) for x in self.sq_params[b])
        p = np.array(points, dtype=np.float64).reshape(-1, 3)
        for _ in range(4):
            f = inside_outside(self.sq_params[b], p)
            ok = np.isfinite(f) & (f > 0.0)
            p[ok] /= (f[ok] ** (0.5 * e1))[:, None]
        s = np.clip(p[:, 2] / a3, -1.0, 1.0)
        u = np.arcsin(np.sign(s) * np.abs(s) ** (1.0 / e1))
        xs = p[:, 0] / (tx * s + 1.0) / a1
        ys = p[:, 1] / (ty * s + 1.0) / a2
        v = np.arctan2(np.sign(ys) * np.abs(ys) ** (1.0 / e2), np.sign(xs) * np.abs(xs) ** (1.0 / e2))
        r = int(self.resolutions[b])
        iu = np.clip(np.searchsorted(self.u_edges[b], u, side="right") - 1, 0, r - 1)
        jv = np.clip(np.searchsorted(self.v_edges[b], v, side="right") - 1, 0, r - 1)
        return int(self.offsets[b]) + (r - 1 - iu) * r + jv

    @classmethod
    def from_model(cls, model, resolutions: Mapping[str, int] | None = None) -> TextureLayout:
        """Texel grids of every part of ``model`` (a BodyModel), R_b from ``resolutions`` (Appendix A.6 defaults)."""
        names = tuple(model.part_names)
        sq = np.ascontiguousarray(model.sq_params, dtype=np.float64)
        res = resolve_resolutions(resolutions, names)
        offsets = np.concatenate([[0], np.cumsum(res * res)]).astype(np.int64)
        cols = {k: [] for k in ("part", "row", "col", "u", "v", "points", "normals")}
        u_edges, v_edges, bounds = [], [], []
        for b in range(len(names)):
            r = int(res[b])
            uc, ue, vc, ve = texel_angles(sq[b], r)
            ii, jj = np.meshgrid(np.arange(r), np.arange(r), indexing="ij")
            uu = uc[r - 1 - ii].ravel()
            vv = vc[jj].ravel()
            cols["part"].append(np.full(r * r, b))
            cols["row"].append(ii.ravel())
            cols["col"].append(jj.ravel())
            cols["u"].append(uu)
            cols["v"].append(vv)
            cols["points"].append(surface_points(sq[b], uu, vv))
            cols["normals"].append(surface_normals(sq[b], uu, vv))
            u_edges.append(ue)
            v_edges.append(ve)
            bounds.append(occlusion_bounds(sq[b]))

        def ro(a, dtype):
            a = np.ascontiguousarray(a, dtype=dtype)
            a.setflags(write=False)
            return a

        flat = {k: np.concatenate(v) for k, v in cols.items()}
        return cls(
            part_names=names,
            resolutions=ro(res, np.int64),
            offsets=ro(offsets, np.int64),
            part=ro(flat["part"], np.int64),
            row=ro(flat["row"], np.int64),
            col=ro(flat["col"], np.int64),
            u=ro(flat["u"], np.float64),
            v=ro(flat["v"], np.float64),
            points=ro(flat["points"], np.float64),
            normals=ro(flat["normals"], np.float64),
            u_edges=tuple(ro(e, np.float64) for e in u_edges),
            v_edges=tuple(ro(e, np.float64) for e in v_edges),
            sq_params=ro(sq, np.float64),
            bounds=ro(bounds, np.float64),
        )
