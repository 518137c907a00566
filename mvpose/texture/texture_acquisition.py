"""Texture acquisition (§3.8): fused, normalised-RGB texture maps of posed bodies from multi-camera images.

For each texel of each body part (:class:`TextureLayout`) and each pose, the
texel's surface point is sampled in the camera that sees it best: among the
cameras where the texel faces the camera (cos of the angle between the
surface normal and the ray to the camera centre above ``min_cos``), lies in
front of it, projects inside the image and is not hidden by another body
part on the segment from the camera centre to the point (the paper's
collision test on the ray, done exactly against the other superquadrics),
the one with the smallest normal-ray angle.  The colour is the bilinear
interpolation of the BGR image at the projected point (with lens
distortion), in the normalised RGB space of §3.8

    r = R / L,  g = G / L,  b = B / L,   L = (1/|K|) Σ_{k∈K} (R_k + G_k + B_k),

L the average luminance over the scene pixels K of that camera's image
(all pixels by default; :func:`scene_luminance` estimates it from every
``stride``-th row and column, which for a natural image is within a fraction
of a percent of the full mean at 1/stride² of the cost).  Maps are returned
as (r, g, b) in that order.

Images are the full-resolution BGR uint8 frames and the cameras the
full-resolution :class:`PinholeCamera` of the sequence calibration (an entry
of ``images`` may be None: that camera is not used).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mvpose.body.kinematics import as_pose_batch, forward_kinematics
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import MvposeError
from mvpose.texture import _texture_kernels as _k
from mvpose.texture.texture_layout import TextureLayout

#: Cosine of the largest normal-ray angle at which a texel is sampled (75.5°): grazing views sample the
#: silhouette border, where a small pose error lands on the background.
DEFAULT_MIN_COS = 0.25
#: Row / column step of the scene-luminance estimate.
DEFAULT_LUMINANCE_STRIDE = 4
#: Camera counts the kernels are compiled for (the image tuple is padded to the next one).
_CAMERA_BUCKETS = (4, 8, 16, 32)
_DUMMY_IMAGE = np.zeros((1, 1, 3), dtype=np.uint8)


def _check_image(image, what: str) -> np.ndarray:
    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise MvposeError(f"{what} must be a BGR uint8 image of shape (H, W, 3), got {a.dtype} {a.shape}")
    return np.ascontiguousarray(a)


def scene_luminance(image, *, mask=None, stride: int = DEFAULT_LUMINANCE_STRIDE) -> float:
    """L of §3.8: the mean of R + G + B over the scene pixels of a BGR uint8 image (H, W, 3).

    ``mask`` (H, W), nonzero on the pixels K to average (default: the whole image); without a mask the
    mean is taken over the pixels [::stride, ::stride].
    """
    img = _check_image(image, "image")
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != img.shape[:2]:
            raise MvposeError(f"luminance mask has shape {m.shape}, the image is {img.shape[:2]} (rows, columns)")
        sel = img[m != 0]
        if sel.shape[0] == 0:
            raise MvposeError("luminance mask selects no pixel; pass mask=None to use the whole image")
        return float(sel.astype(np.int64).sum(axis=1).mean())
    s = int(stride)
    if s < 1:
        raise MvposeError(f"luminance stride must be >= 1 pixel, got {stride}")
    return float(_k.scene_luminance(img, s))


def normalised_rgb(image, luminance: float | None = None) -> np.ndarray:
    """(H, W, 3) float64 normalised (r, g, b) = (R, G, B) / L of a BGR uint8 image (L: :func:`scene_luminance`).

    ``luminance`` None computes L over every pixel of the image.
    """
    img = _check_image(image, "image")
    lum = scene_luminance(img, stride=1) if luminance is None else float(luminance)
    if not lum > 0.0:
        raise MvposeError(f"scene luminance must be > 0 to normalise colours, got {lum} (a black image?)")
    return img[..., ::-1].astype(np.float64) / lum


@dataclass(frozen=True, eq=False)
class CameraStack:
    """The cameras and images of one frame, as the kernels take them.

    images : tuple of BGR uint8 (H, W, 3) arrays, padded with 1 x 1 dummies to a compiled camera count.
    luminance : (C,) L per camera (NaN where unusable); inv_luminance : (C',) 1 / L (0 where unusable or
    padding); table : (C', CAM_FIELDS) camera table (see :mod:`mvpose.texture._texture_kernels`).
    """

    images: tuple
    luminance: np.ndarray
    inv_luminance: np.ndarray
    table: np.ndarray

    @property
    def n_cameras(self) -> int:
        """Number of cameras given (without the padding)."""
        return int(self.luminance.shape[0])

    @property
    def usable(self) -> np.ndarray:
        """(C,) bool: the camera has an image with a positive luminance."""
        return self.table[: self.n_cameras, 26] != 0.0


def camera_row(cam: PinholeCamera) -> np.ndarray:
    """One row of the kernels' camera table (usable flag 0)."""
    row = np.zeros(_k.CAM_FIELDS)
    row[0:9] = cam.R.ravel()
    row[9:12] = cam.t
    row[12:15] = cam.centre
    row[15:19] = (cam.fx, cam.fy, cam.cx, cam.cy)
    row[19:24] = cam.dist
    row[24:26] = cam.size
    return row


def stack_cameras(
    images: Sequence,
    cameras: Sequence[PinholeCamera],
    *,
    luminance: Sequence[float | None] | None = None,
    luminance_stride: int = DEFAULT_LUMINANCE_STRIDE,
) -> CameraStack:
    """Validate one frame's images (BGR uint8 or None) and full-resolution cameras; compute each L.

    ``luminance`` : optional per-camera L (None entries are computed).  A camera whose image is None or
    whose luminance is 0 (black image) is marked unusable.
    """
    imgs = list(images)
    cams = list(cameras)
    if len(imgs) != len(cams):
        raise MvposeError(f"got {len(imgs)} images but {len(cams)} cameras; give one image (or None) per camera")
    if len(cams) == 0:
        raise MvposeError("texture acquisition needs at least one camera")
    if len(cams) > _CAMERA_BUCKETS[-1]:
        raise MvposeError(f"texture acquisition supports at most {_CAMERA_BUCKETS[-1]} cameras, got {len(cams)}")
    lums = [None] * len(cams) if luminance is None else list(luminance)
    if len(lums) != len(cams):
        raise MvposeError(f"got {len(lums)} luminance values for {len(cams)} cameras")
    n_pad = next(b for b in _CAMERA_BUCKETS if b >= len(cams))
    tup = [_DUMMY_IMAGE] * n_pad
    lum = np.full(len(cams), np.nan)
    inv = np.zeros(n_pad)
    table = np.zeros((n_pad, _k.CAM_FIELDS))
    table[:, 24:26] = 1.0
    for c, (img, cam) in enumerate(zip(imgs, cams, strict=True)):
        if not isinstance(cam, PinholeCamera):
            raise MvposeError(f"cameras[{c}] must be a PinholeCamera (full resolution), got {type(cam).__name__}")
        table[c] = camera_row(cam)
        if img is None:
            continue
        a = _check_image(img, f"images[{c}]")
        if not a.flags.writeable:
            a = a.copy()  # the kernels' image tuple must hold one array type (writeable, C-contiguous)
        if a.shape[:2] != (cam.height, cam.width):
            raise MvposeError(
                f"images[{c}] is {a.shape[1]} x {a.shape[0]} px but camera {cam.name!r} is {cam.width} x "
                f"{cam.height}; pass the full-resolution frames with the full-resolution calibration"
            )
        value = scene_luminance(a, stride=luminance_stride) if lums[c] is None else float(lums[c])
        if not np.isfinite(value) or value < 0.0:
            raise MvposeError(f"luminance of camera {c} must be a finite number >= 0, got {lums[c]!r}")
        if value <= 1e-9:
            continue
        tup[c] = a
        lum[c] = value
        inv[c] = 1.0 / value
        table[c, 26] = 1.0
    return CameraStack(tuple(tup), lum, inv, table)


def check_layout(layout: TextureLayout, model) -> None:
    """Raise MvposeError unless ``layout`` was made for ``model``'s superquadrics."""
    if not isinstance(layout, TextureLayout):
        raise MvposeError(f"layout must be a TextureLayout, got {type(layout).__name__}")
    sq = np.asarray(model.sq_params)
    if sq.shape != layout.sq_params.shape or not np.array_equal(sq, layout.sq_params):
        raise MvposeError("the texture layout was made for another body model; build it with TextureLayout.from_model")


@dataclass(frozen=True, eq=False)
class AcquiredTextures:
    """Fused texture maps of N poses at M texels.

    texels : (M,) texel indices into the layout; colours : (N, M, 3) normalised (r, g, b), NaN where no
    camera sees the texel; camera : (N, M) int64 chosen camera (-1: unseen); cos : (N, M) cos of the angle
    between the surface normal and the ray to the chosen camera (0: unseen); luminance : (C,) L per camera.
    """

    texels: np.ndarray
    colours: np.ndarray
    camera: np.ndarray
    cos: np.ndarray
    luminance: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """(N, M) bool: the texel was sampled."""
        return self.camera >= 0


def part_transforms(model, poses, roots) -> np.ndarray:
    """(N, P, 4, 4) part-local -> world transforms of poses (N, 13) rad at roots (N, 3) m."""
    p, r = as_pose_batch(poses, roots)
    return np.ascontiguousarray(forward_kinematics(model, p, r).part_transforms)


def _texel_indices(layout: TextureLayout, texels) -> np.ndarray:
    if texels is None:
        return np.arange(layout.n_texels, dtype=np.int64)
    idx = np.ascontiguousarray(texels, dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < 0 or idx.max() >= layout.n_texels):
        raise MvposeError(f"texel indices must lie in [0, {layout.n_texels})")
    return idx


def kernel_geometry(layout: TextureLayout, stack: CameraStack) -> tuple:
    """The layout and camera arrays in the argument order of the kernels (after ``transforms, texels``)."""
    return (
        layout.part,
        layout.points,
        layout.normals,
        layout.sq_params,
        layout.bounds,
        stack.table,
    )


def acquire_textures(
    layout: TextureLayout,
    model,
    images: Sequence,
    cameras: Sequence[PinholeCamera],
    poses,
    roots,
    *,
    texels=None,
    min_cos: float = DEFAULT_MIN_COS,
    occlusion: bool = True,
    luminance: Sequence[float | None] | None = None,
    luminance_stride: int = DEFAULT_LUMINANCE_STRIDE,
) -> AcquiredTextures:
    """Fused texture maps (§3.8) of poses (N, 13) rad at roots (N, 3) world m from one multi-camera frame.

    ``images`` : per camera a full-resolution BGR uint8 frame or None; ``cameras`` : the full-resolution
    PinholeCameras in the same order.  ``texels`` : texel indices to acquire (default: all).
    ``occlusion`` False skips the ray test against the other body parts (for comparisons only).
    ``luminance`` : optional per-camera L (see :func:`stack_cameras`).
    """
    check_layout(layout, model)
    if not -1.0 <= float(min_cos) < 1.0:
        raise MvposeError(f"min_cos must lie in [-1, 1), got {min_cos}")
    transforms = part_transforms(model, poses, roots)
    idx = _texel_indices(layout, texels)
    stack = stack_cameras(images, cameras, luminance=luminance, luminance_stride=luminance_stride)
    n, m = transforms.shape[0], idx.shape[0]
    colours = np.empty((n, m, 3))
    camera = np.empty((n, m), dtype=np.int64)
    cos = np.empty((n, m))
    if n and m:
        _k.acquire_kernel(
            stack.images,
            stack.inv_luminance,
            transforms,
            idx,
            *kernel_geometry(layout, stack),
            float(min_cos),
            bool(occlusion),
            colours,
            camera,
            cos,
        )
    return AcquiredTextures(idx, colours, camera, cos, stack.luminance)
