"""Triangle mesh of the whole body model, built once and reused for every render.

Each part's superquadric (Hofmann & Gavrila 2012, §3.2, eq. 1) is
tessellated in its own local frame (metres) by
:func:`mvpose.body.surface_sampling.tessellate`; the per-part meshes are
concatenated so that one rasteriser call draws the body.  Vertices stay in
their part's local frame: a pose only changes the per-part transforms
(local -> world), never the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


def _readonly(a: np.ndarray, dtype) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=dtype)
    a.flags.writeable = False
    return a


#: Stand-in for :attr:`BodyMesh.edge_table` where a mesh has none, for kernels that take the table and a flag
#: (read-only like a mesh's table: the same numba type, one compilation).
NO_EDGE_TABLE = tuple(_readonly(np.zeros(1), np.int64) for _ in range(7))


@dataclass(frozen=True, eq=False)
class BodyMesh:
    """Concatenated per-part meshes (read-only contiguous arrays).

    vertices : (V, 3) float64, superquadric-local coordinates of each vertex (m).
    vertex_part : (V,) int32, part index of each vertex.
    triangles : (T, 3) int32, indices into ``vertices``, outward (counter-clockwise
        seen from outside) winding.
    triangle_part : (T,) int32, part index of each triangle.
    n_parts : number of parts P (part indices lie in [0, P)).
    """

    vertices: np.ndarray
    vertex_part: np.ndarray
    triangles: np.ndarray
    triangle_part: np.ndarray
    n_parts: int

    def __post_init__(self) -> None:
        v = _readonly(self.vertices, np.float64)
        vp = _readonly(self.vertex_part, np.int32)
        tr = _readonly(self.triangles, np.int32)
        tp = _readonly(self.triangle_part, np.int32)
        n_parts = int(self.n_parts)
        if not 1 <= n_parts <= 127:
            raise ValueError(f"BodyMesh: n_parts must lie in [1, 127] (int8 labels), got {n_parts}")
        if v.ndim != 2 or v.shape[1] != 3 or not np.isfinite(v).all():
            raise ValueError(f"BodyMesh: vertices must be finite (V, 3), got shape {v.shape}")
        if vp.shape != (v.shape[0],):
            raise ValueError(f"BodyMesh: vertex_part must have shape ({v.shape[0]},), got {vp.shape}")
        if tr.ndim != 2 or tr.shape[1] != 3 or tp.shape != (tr.shape[0],):
            raise ValueError(
                f"BodyMesh: triangles must be (T, 3) and triangle_part (T,), got {tr.shape} and {tp.shape}"
            )
        if tr.size and (tr.min() < 0 or tr.max() >= v.shape[0]):
            raise ValueError(f"BodyMesh: triangle indices must lie in [0, {v.shape[0]})")
        for name, parts in (("vertex_part", vp), ("triangle_part", tp)):
            if parts.size and (parts.min() < 0 or parts.max() >= n_parts):
                raise ValueError(f"BodyMesh: {name} must lie in [0, {n_parts})")
        if tr.size and not np.array_equal(vp[tr[:, 0]], tp):
            raise ValueError("BodyMesh: triangle_part must equal the part of each triangle's vertices")
        for name, a in (
            ("vertices", v),
            ("vertex_part", vp),
            ("triangles", tr),
            ("triangle_part", tp),
        ):
            object.__setattr__(self, name, a)
        object.__setattr__(self, "n_parts", n_parts)

    @cached_property
    def edge_table(self) -> tuple[np.ndarray, ...] | None:
        """Per-part edge adjacency for the one-polygon-per-part silhouette fill, or None where it does not apply.

        (vertex_offsets, triangle_offsets, edge_offsets, edge_v0, edge_v1, edge_ta, edge_tb): part p owns
        vertices ``vertex_offsets[p]:vertex_offsets[p + 1]`` and likewise triangles and edges; undirected edge
        k runs ``edge_v0[k]`` -> ``edge_v1[k]`` in triangle ``edge_ta[k]``'s winding and the other way in
        ``edge_tb[k]``'s.  None unless every part's vertices and triangles are contiguous and every part is
        closed and consistently wound (each edge used once in each direction), as
        :meth:`from_params` builds them.
        """
        vp, tp, tr = self.vertex_part, self.triangle_part, self.triangles
        if np.any(np.diff(vp) < 0) or np.any(np.diff(tp) < 0) or tr.shape[0] == 0:
            return None
        vertex_offsets = np.searchsorted(vp, np.arange(self.n_parts + 1)).astype(np.int64)
        triangle_offsets = np.searchsorted(tp, np.arange(self.n_parts + 1)).astype(np.int64)
        # Directed edges a->b, b->c, c->a of every triangle; sorted by their undirected key.
        start = tr.ravel().astype(np.int64)
        end = tr[:, [1, 2, 0]].ravel().astype(np.int64)
        tri = np.repeat(np.arange(tr.shape[0], dtype=np.int64), 3)
        lo, hi = np.minimum(start, end), np.maximum(start, end)
        order = np.lexsort((start > end, hi, lo))
        lo, hi, forward, tri = lo[order], hi[order], (start < end)[order], tri[order]
        if lo.size % 2 or np.any(lo[0::2] != lo[1::2]) or np.any(hi[0::2] != hi[1::2]):
            return None  # an edge not shared by exactly two triangles
        if not (np.all(forward[0::2]) and not np.any(forward[1::2])):
            return None  # an edge used twice in one direction: inconsistent winding
        edge_v0, edge_v1, edge_ta, edge_tb = lo[0::2], hi[0::2], tri[0::2], tri[1::2]
        edge_part = vp[edge_v0]
        if np.any(np.diff(edge_part) < 0):
            return None
        edge_offsets = np.searchsorted(edge_part, np.arange(self.n_parts + 1)).astype(np.int64)
        out = tuple(
            np.ascontiguousarray(a, dtype=np.int64)
            for a in (vertex_offsets, triangle_offsets, edge_offsets, edge_v0, edge_v1, edge_ta, edge_tb)
        )
        for a in out:
            a.flags.writeable = False
        return out

    @property
    def polygon_fill_args(self) -> tuple[tuple[np.ndarray, ...], bool]:
        """(edge table, use polygons) as the mask kernels take them: :attr:`edge_table` and True, or
        :data:`NO_EDGE_TABLE` and False for a mesh without one (filled triangle by triangle)."""
        table = self.edge_table
        return (NO_EDGE_TABLE, False) if table is None else (table, True)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    @classmethod
    def from_params(cls, sq_params, n_u: int = 16, n_v: int = 24) -> BodyMesh:
        """Tessellate each row of ``sq_params`` (P, 7) with ``n_u`` x ``n_v`` samples."""
        from mvpose.body.surface_sampling import tessellate

        params = np.asarray(sq_params, dtype=np.float64)
        if params.ndim != 2 or params.shape[1] != 7:
            raise ValueError(f"sq_params must have shape (P, 7) (a1, a2, a3, e1, e2, tx, ty), got {params.shape}")
        if int(n_u) < 2 or int(n_v) < 3:
            raise ValueError(f"need n_u >= 2 and n_v >= 3 samples, got n_u={n_u}, n_v={n_v}")
        verts, tris, vparts, tparts = [], [], [], []
        offset = 0
        for p in range(params.shape[0]):
            v, t = tessellate(params[p], int(n_u), int(n_v))
            verts.append(np.asarray(v, dtype=np.float64))
            tris.append(np.asarray(t, dtype=np.int64) + offset)
            vparts.append(np.full(len(v), p, dtype=np.int32))
            tparts.append(np.full(len(t), p, dtype=np.int32))
            offset += len(v)
        return cls(
            np.concatenate(verts),
            np.concatenate(vparts),
            np.concatenate(tris),
            np.concatenate(tparts),
            params.shape[0],
        )

    @classmethod
    def from_model(cls, model, n_u: int = 16, n_v: int = 24) -> BodyMesh:
        """Mesh of a :class:`mvpose.body.body_model.BodyModel` (uses ``model.sq_params``)."""
        return cls.from_params(model.sq_params, n_u, n_v)
