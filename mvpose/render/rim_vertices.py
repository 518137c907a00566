"""Rim (contour) vertices of the posed body model in a view (§3.6.3).

Hofmann & Gavrila (2012), §3.6.3: the contour of the model in view c is
approximated by densely, evenly sampled surface vertices (Pilu & Fisher
1995; :func:`mvpose.body.surface_sampling.sample_surface`).  Two
neighbouring grid vertices lie on the contour when the sign of
``n . (p - c)`` (normal against the ray from the camera centre c; for an
orthographic view ``n . d`` with d the viewing direction) changes between
them; the vertex on the front-facing side (``n . (p - c) < 0``) is taken.
Vertices occluded by other parts are removed with the inside-outside
function (eq. 1):

(i)  a vertex inside another part (F < 1) is dropped;
(ii) with ``silhouette_only`` (default) a vertex whose camera line (the full
     line through the camera centre, both in front of and behind the vertex)
     passes through another part's interior is dropped as well: its
     projection falls inside that part's silhouette, so it is not on the outer
     silhouette contour that the chamfer distance of eq. 10 compares with.
     The line is clipped to the other part's local bounding box and the
     minimum of F along it is searched (samples + golden section).  A line
     (or point) outside an ellipsoid that contains the part
     (:func:`~mvpose.render._rim_kernels.superset_ellipsoids`) is answered
     without evaluating F: the same answers, a third less time per extraction.
     So is one whose nearest point to the part's centre is outside and that
     misses the part's two superset half-cones
     (:func:`~mvpose.render._rim_kernels.superset_cones`): 55 of 123
     fruitless searches per extraction of three views, the same answers.

The grids are built once per body model (:meth:`ContourSampler.from_model`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose.render import _rim_kernels as _k

#: default grid spacing of the contour vertices (m)
DEFAULT_SPACING = 0.01


#: The occlusion test's line search (ii): evenly spaced samples, then golden-section refinement steps.
LINE_SAMPLES = 6
LINE_REFINE = 12


def _readonly(a, dtype) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=dtype)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class RimVertices:
    """Contour vertices of one pose in one view.

    part : (M,) int32, the part each vertex lies on.
    local : (M, 3) float64, superquadric-local position (m), fixed on the part.
    world : (M, 3) float64, world position (m) for the pose they were found at.
    """

    part: np.ndarray
    local: np.ndarray
    world: np.ndarray

    def __post_init__(self) -> None:
        part = _readonly(self.part, np.int32)
        local = _readonly(self.local, np.float64)
        world = _readonly(self.world, np.float64)
        m = part.shape[0]
        if part.ndim != 1 or local.shape != (m, 3) or world.shape != (m, 3):
            raise ValueError(
                f"RimVertices: need part (M,), local (M, 3), world (M, 3); got {part.shape}, "
                f"{local.shape}, {world.shape}"
            )
        object.__setattr__(self, "part", part)
        object.__setattr__(self, "local", local)
        object.__setattr__(self, "world", world)

    def __len__(self) -> int:
        return int(self.part.shape[0])

    def moved(self, part_transforms) -> RimVertices:
        """The same vertices (same parts and local points) carried by another pose."""
        T = np.asarray(part_transforms, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"part_transforms must have shape (P, 4, 4), got {T.shape}")
        if len(self) and self.part.max() >= T.shape[0]:
            raise ValueError(f"rim vertices use part {self.part.max()}, only {T.shape[0]} given")
        t = T[self.part]
        world = np.einsum("mij,mj->mi", t[:, :3, :3], self.local) + t[:, :3, 3]
        return RimVertices(self.part, self.local, world)


@dataclass(frozen=True, eq=False)
class ContourSampler:
    """Per-part equal-distance surface grids, flattened (built once per body model).

    points, normals : (N, 3) local grid points and unit outward normals.
    normal_dot_point : (N,) n . p (local), for the rim sign test.
    part : (N,) int32 part of each grid point.
    offsets : (P+1,) rows of each part; shapes : (P, 2) (nu, nv) of each grid.
    poles : (P,) bool, first/last grid rows are the poles.
    params : (P, 7) superquadric parameters; box_lo, box_hi : (P, 3) local
        bounding boxes of the parts (taper included).
    spacing : grid spacing (m).
    """

    points: np.ndarray
    normals: np.ndarray
    normal_dot_point: np.ndarray
    part: np.ndarray
    offsets: np.ndarray
    shapes: np.ndarray
    poles: np.ndarray
    params: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray
    spacing: float

    @property
    def n_parts(self) -> int:
        return int(self.shapes.shape[0])

    @classmethod
    def from_params(cls, sq_params, spacing: float = DEFAULT_SPACING, grids: dict | None = None) -> ContourSampler:
        """Grids of each row of ``sq_params`` (P, 7) with about ``spacing`` m between vertices.

        ``grids``: a dict that keeps each part's grid by its parameters and spacing, so that samplers of bodies
        that share parts (both arms of one body; the bodies of a shape search) sample each part once.
        """
        from mvpose.body.surface_sampling import sample_surface

        params = np.asarray(sq_params, dtype=np.float64)
        if params.ndim != 2 or params.shape[1] != 7:
            raise ValueError(f"sq_params must have shape (P, 7), got {params.shape}")
        if not (np.isfinite(spacing) and spacing > 0.0):
            raise ValueError(f"spacing must be a positive distance in metres, got {spacing}")
        pts, nrm, prt, shapes, poles = [], [], [], [], []
        offsets = [0]
        for p in range(params.shape[0]):
            key = (*params[p].tolist(), float(spacing))
            grid = None if grids is None else grids.get(key)
            if grid is None:
                grid = sample_surface(params[p], float(spacing))
                if grids is not None:
                    grids[key] = grid
            nu, nv = grid.points.shape[:2]
            pts.append(grid.points.reshape(-1, 3))
            nrm.append(grid.normals.reshape(-1, 3))
            prt.append(np.full(nu * nv, p, dtype=np.int32))
            shapes.append((nu, nv))
            first, last = grid.points[0], grid.points[-1]
            poles.append(bool(np.ptp(first, axis=0).max() < 1e-12 and np.ptp(last, axis=0).max() < 1e-12))
            offsets.append(offsets[-1] + nu * nv)
        a1, a2, a3 = params[:, 0], params[:, 1], params[:, 2]
        margin = 1e-6
        half = (
            np.stack([a1 * (1.0 + np.abs(params[:, 5])), a2 * (1.0 + np.abs(params[:, 6])), a3], axis=1) * (1.0 + 1e-9)
            + margin
        )
        points = np.concatenate(pts)
        normals = np.concatenate(nrm)
        return cls(
            points=_readonly(points, np.float64),
            normals=_readonly(normals, np.float64),
            normal_dot_point=_readonly(np.einsum("ij,ij->i", normals, points), np.float64),
            part=_readonly(np.concatenate(prt), np.int32),
            offsets=_readonly(offsets, np.int64),
            shapes=_readonly(shapes, np.int64),
            poles=_readonly(poles, np.bool_),
            params=_readonly(params, np.float64),
            box_lo=_readonly(-half, np.float64),
            box_hi=_readonly(half, np.float64),
            spacing=float(spacing),
        )

    @classmethod
    def from_model(cls, model, spacing: float = DEFAULT_SPACING) -> ContourSampler:
        """Grids of a :class:`mvpose.body.body_model.BodyModel` (uses ``model.sq_params``)."""
        return cls.from_params(model.sq_params, spacing)

    def rim(
        self,
        part_transforms,
        camera,
        silhouette_only: bool = True,
        n_samples: int = LINE_SAMPLES,
        n_refine: int = LINE_REFINE,
    ) -> RimVertices:
        """Visible rim vertices of the pose ``part_transforms`` (P, 4, 4) in ``camera``.

        ``camera``: a PinholeCamera (rays from its centre) or an
        OrthographicCamera (its fixed viewing direction).  ``n_samples`` and
        ``n_refine`` set the line search of the occlusion test (ii).
        """
        T = np.asarray(part_transforms, dtype=np.float64)
        if T.shape != (self.n_parts, 4, 4):
            raise ValueError(f"part_transforms must have shape ({self.n_parts}, 4, 4) for one pose, got {T.shape}")
        T = np.ascontiguousarray(T)
        if hasattr(camera, "K") and hasattr(camera, "centre"):
            centre = np.ascontiguousarray(camera.centre, dtype=np.float64)
            view_dir = np.zeros(3)
            perspective = True
        elif hasattr(camera, "view_direction"):
            centre = np.zeros(3)
            view_dir = np.ascontiguousarray(camera.view_direction, dtype=np.float64)
            perspective = False
        else:
            raise TypeError(f"camera must be a PinholeCamera or an OrthographicCamera, got {type(camera).__name__}")
        if int(n_samples) < 1 or int(n_refine) < 0:
            raise ValueError(f"need n_samples >= 1 and n_refine >= 0, got {n_samples}, {n_refine}")
        n = self.points.shape[0]
        world = np.empty((n, 3))
        keep = np.empty(n, dtype=np.bool_)
        kept = np.empty(n, dtype=np.int64)
        count = _k.rim_vertices_kernel(
            self.points,
            self.normals,
            self.normal_dot_point,
            self.offsets,
            self.shapes,
            self.poles,
            self.params,
            self.box_lo,
            self.box_hi,
            T,
            centre,
            view_dir,
            perspective,
            bool(silhouette_only),
            int(n_samples),
            int(n_refine),
            world,
            keep,
            kept,
        )
        idx = kept[:count]
        return RimVertices(self.part[idx], self.points[idx], world[idx])


def rim_vertices(sampler: ContourSampler, part_transforms, camera, silhouette_only: bool = True) -> RimVertices:
    """Functional form of :meth:`ContourSampler.rim`."""
    return sampler.rim(part_transforms, camera, silhouette_only=silhouette_only)
