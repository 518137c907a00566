"""Z-buffer silhouette rendering of the body mesh (§3.4.2 exemplars, §3.6.2 verification).

:func:`render_silhouette` projects the vertices of a :class:`BodyMesh`
posed by ``part_transforms`` (P, 4, 4, superquadric-local -> world) into a
:class:`~mvpose.cameras.pinhole.PinholeCamera` (perspective, with lens
distortion applied per vertex) or an
:class:`~mvpose.cameras.orthographic.OrthographicCamera` (exemplars), and
fills the triangles with a z-buffer.

Conventions: pixel (i, j) has its centre at image coordinates (x, y) =
(j, i) (OpenCV); a pixel is covered when its centre is inside a triangle
(top-left fill rule, vertices snapped to 1/256 px).  Perspective triangles
with a vertex at camera depth ``z <= near`` are rejected (not clipped), as
are triangles with a vertex projected more than 2^20 px from the origin.
Only front-facing triangles are drawn, which is exact for the closed
outward-wound meshes of :class:`BodyMesh`.

Speed: when ``out`` (a previous :class:`Rendering` of the same image size)
is passed, its buffers are reused and only its previous bounding box and
the new one are cleared, not the whole image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose.render import _raster_kernels as _k
from mvpose.render.body_mesh import BodyMesh

#: Default near plane (camera z, metres) below which perspective triangles are rejected.
DEFAULT_NEAR = 0.05


@dataclass(frozen=True, eq=False)
class Rendering:
    """A rendered silhouette; arrays are (H, W) and may be reused by the next render.

    mask : uint8, 255 where the body covers the pixel centre, else 0.
    labels : int8, part index of the nearest surface, -1 for background (None for a mask-only render).
    depth : float32 (None for a mask-only render), camera z (perspective, metres along the optical axis) or
        signed depth along the view direction (orthographic), inf for background.
    bbox : (x0, y0, x1, y1) half-open pixel box outside of which every pixel is
        background ((0, 0, 0, 0) when nothing is visible).
    n_triangles : number of triangles that reached the image.
    """

    mask: np.ndarray
    labels: np.ndarray | None
    depth: np.ndarray | None
    bbox: tuple[int, int, int, int]
    n_triangles: int = 0

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return int(self.mask.shape[1]), int(self.mask.shape[0])

    def crop(self) -> tuple[slice, slice]:
        """(rows, cols) slices of the bounding box, e.g. ``r.mask[r.crop()]``."""
        x0, y0, x1, y1 = self.bbox
        return slice(y0, y1), slice(x0, x1)


def _camera_kind(camera) -> str:
    # duck-typed so that this module does not import the camera classes eagerly
    if hasattr(camera, "K") and hasattr(camera, "dist"):
        return "pinhole"
    if hasattr(camera, "scale") and hasattr(camera, "centre") and hasattr(camera, "R"):
        return "orthographic"
    raise TypeError(f"camera must be a PinholeCamera or an OrthographicCamera, got {type(camera).__name__}")


def _buffers(out: Rendering | None, width: int, height: int, mask_only: bool = False):
    # Mask-only renders carry 1 x 1 placeholders for the labels and depth that they never touch.
    lw, lh = (1, 1) if mask_only else (width, height)
    if out is None:
        mask = np.empty((height, width), dtype=np.uint8)
        labels = np.empty((lh, lw), dtype=np.int8)
        depth = np.empty((lh, lw), dtype=np.float32)
        old = np.array([0, 0, width, height], dtype=np.int64)
        return mask, labels, depth, old
    if not isinstance(out, Rendering):
        raise TypeError(f"out must be a Rendering from an earlier call, got {type(out).__name__}")
    if out.size != (width, height):
        raise ValueError(
            f"out has image size {out.size}, the camera has {(width, height)}; pass out=None "
            "or a Rendering of the camera's size"
        )
    if (out.labels is None) != mask_only:
        raise ValueError(
            "out must come from a render of the same kind: a mask-only rendering has no labels or depth "
            "to reuse (pass out=None)"
        )
    if mask_only:
        if out.mask.dtype != np.uint8 or not out.mask.flags.c_contiguous or not out.mask.flags.writeable:
            raise ValueError("out.mask must be a writeable C-contiguous uint8 array")
        return out.mask, np.empty((1, 1), np.int8), np.empty((1, 1), np.float32), np.asarray(out.bbox, dtype=np.int64)
    for name, a, dt in (
        ("mask", out.mask, np.uint8),
        ("labels", out.labels, np.int8),
        ("depth", out.depth, np.float32),
    ):
        if a.dtype != dt or not a.flags.c_contiguous or not a.flags.writeable:
            raise ValueError(f"out.{name} must be a writeable C-contiguous {np.dtype(dt)} array")
    return out.mask, out.labels, out.depth, np.asarray(out.bbox, dtype=np.int64)


def _transforms(part_transforms, n_parts: int) -> np.ndarray:
    T = np.asarray(part_transforms, dtype=np.float64)
    if T.shape != (n_parts, 4, 4):
        raise ValueError(
            f"part_transforms must have shape ({n_parts}, 4, 4) (one pose, local -> world), "
            f"got {T.shape}; pass fk.part_transforms[i] for pose i"
        )
    return np.ascontiguousarray(T)


def render_silhouette(
    mesh: BodyMesh,
    part_transforms,
    camera,
    out: Rendering | None = None,
    near: float = DEFAULT_NEAR,
    mask_only: bool = False,
) -> Rendering:
    """Render the posed body mesh into ``camera``'s image (mask, part labels, depth).

    ``part_transforms`` : (P, 4, 4) superquadric-local -> world of one pose.
    ``camera`` : PinholeCamera or OrthographicCamera; the image is ``camera.size`` (w, h).
    ``out`` : an earlier Rendering of the same size (and kind) whose buffers are reused
    (they are overwritten; the returned Rendering shares them).
    ``near`` : perspective near plane in metres.
    ``mask_only`` : only the silhouette (pinhole cameras): the same mask without the z-buffer;
    the Rendering's ``labels`` and ``depth`` are None.
    """
    if not isinstance(mesh, BodyMesh):
        raise TypeError(f"mesh must be a BodyMesh, got {type(mesh).__name__}")
    T = _transforms(part_transforms, mesh.n_parts)
    kind = _camera_kind(camera)
    if mask_only and kind != "pinhole":
        raise ValueError("mask_only renders need a PinholeCamera")
    width, height = (int(s) for s in camera.size)
    mask, labels, depth, old = _buffers(out, width, height, bool(mask_only))
    bbox = np.zeros(4, dtype=np.int64)
    if kind == "pinhole":
        if not near > 0.0:
            raise ValueError(f"near must be > 0 metres, got {near}")
        K = camera.K
        n = _k.render_perspective(
            mesh.vertices,
            mesh.vertex_part,
            mesh.triangles,
            mesh.triangle_part,
            T,
            camera.R,
            camera.t,
            K[0, 0],
            K[1, 1],
            K[0, 2],
            K[1, 2],
            camera.dist,
            float(near),
            old,
            mask,
            labels,
            depth,
            bbox,
            bool(mask_only),
        )
    else:
        n = _k.render_orthographic(
            mesh.vertices,
            mesh.vertex_part,
            mesh.triangles,
            mesh.triangle_part,
            T,
            camera.R,
            camera.scale,
            camera.centre[0],
            camera.centre[1],
            old,
            mask,
            labels,
            depth,
            bbox,
        )
    box = (int(bbox[0]), int(bbox[1]), int(bbox[2]), int(bbox[3]))
    if mask_only:
        return Rendering(mask, None, None, box, int(n))
    return Rendering(mask, labels, depth, box, int(n))
