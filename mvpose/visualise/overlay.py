"""Draw the estimated body model over camera images and tile the views side by side (``mvpose render``).

Each camera view becomes a *tile*: the camera image resized to a common height, with

* the model's silhouette in the estimated pose, rendered by the z-buffer renderer of
  :mod:`mvpose.render.rasterize` straight at the tile's resolution (the camera
  :meth:`~mvpose.cameras.pinhole.PinholeCamera.scaled` to the tile, lens distortion applied per mesh
  vertex), filled semi-transparently and outlined;
* the keypoint skeleton: Head (head centre), Neck (the midpoint of the two shoulder joints, as in the TRC
  export), shoulders, elbows, wrists and the torso centre, projected at full resolution with the camera's
  distortion and mapped into the tile with ``cv2.resize``'s pixel-centre rule, u' = s (u + 0.5) - 0.5;
  the subject's left side in blue, the right side in orange, the centre line in yellow;
* the camera name in the top-left corner.

The tiles sit side by side under a header band (frame number, time, likelihood); when one row would be
wider than ``max_width`` the tiles are split into several rows of equal counts.  Images are BGR ``uint8``
(OpenCV's order) throughout.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from mvpose.visualise import RenderError

#: Names of the drawn skeleton points, in the order of :func:`skeleton_points`.
SKELETON_NAMES: tuple[str, ...] = (
    "Head",
    "Neck",
    "LShoulder",
    "LElbow",
    "LWrist",
    "RShoulder",
    "RElbow",
    "RWrist",
    "Torso",
)
#: Side of each skeleton point: "c" centre, "l" the subject's left, "r" right.
SKELETON_SIDES: tuple[str, ...] = ("c", "c", "l", "l", "l", "r", "r", "r", "c")
#: Bones as pairs of indices into :data:`SKELETON_NAMES`; a bone takes the colour of its second point.
SKELETON_EDGES: tuple[tuple[int, int], ...] = ((0, 1), (1, 2), (2, 3), (3, 4), (1, 5), (5, 6), (6, 7), (1, 8))

#: Colours (BGR).
LEFT_COLOUR = (255, 150, 0)
RIGHT_COLOUR = (0, 120, 255)
CENTRE_COLOUR = (0, 220, 255)
SILHOUETTE_COLOUR = (90, 230, 90)
TEXT_COLOUR = (255, 255, 255)
WARNING_COLOUR = (80, 80, 255)
SIDE_COLOURS = {"l": LEFT_COLOUR, "r": RIGHT_COLOUR, "c": CENTRE_COLOUR}

#: Widest composed frame (px) before the tiles wrap into several rows.
MAX_WIDTH = 3840
#: Smallest tile height (px) accepted.
MIN_HEIGHT = 16
#: Points nearer to a camera than this (m, camera z) are not drawn.
NEAR = 0.05

_SHIFT = 4  # sub-pixel bits for cv2 drawing
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def skeleton_points(keypoints: np.ndarray) -> np.ndarray:
    """(..., 9, 3) skeleton points (:data:`SKELETON_NAMES`) from (..., 8, 3) keypoints B (docs/contracts.md order)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape[-2:] != (8, 3):
        raise ValueError(f"keypoints must have shape (..., 8, 3) in the order of eq. 7's set B, got {kp.shape}")
    neck = 0.5 * (kp[..., 2, :] + kp[..., 5, :])
    head, limbs, torso = kp[..., 1, :], [kp[..., k, :] for k in range(2, 8)], kp[..., 0, :]
    return np.stack([head, neck, *limbs, torso], axis=-2)


# -- layout -------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TileLayout:
    """Where each camera's tile sits in the composed frame.

    ``scales[c]``: tile pixels per image pixel of camera c; ``tile_sizes[c]``: its tile (width, height);
    ``origins[c]``: the tile's top-left corner (x, y) in the frame; ``header``: height of the text band
    at the top; ``size``: (width, height) of the composed frame, both even (as video codecs want).
    """

    scales: tuple[float, ...]
    tile_sizes: tuple[tuple[int, int], ...]
    origins: tuple[tuple[int, int], ...]
    header: int
    size: tuple[int, int]

    @property
    def n_tiles(self) -> int:
        return len(self.scales)

    @property
    def font_scale(self) -> float:
        """cv2 font scale of the header and labels."""
        return self.header / 42.0


def _even(n: int) -> int:
    return n + (n % 2)


def tile_layout(
    image_sizes: Sequence[tuple[int, int]],
    height: int,
    max_width: int = MAX_WIDTH,
    header: int | None = None,
) -> TileLayout:
    """Layout of one tile per image size (w, h), each resized to ``height`` px, side by side under a header.

    Tiles keep their aspect ratio (a portrait 1088x1920 view at 540 px is 306x540).  When one row is wider
    than ``max_width`` the tiles are split, in order, into the fewest rows of equal counts that fit (a
    single tile wider than ``max_width`` keeps its size).  Rows are centred.  ``header`` defaults to
    about 6 % of ``height`` (at least 16 px).
    """
    sizes = [(int(w), int(h)) for w, h in image_sizes]
    if not sizes:
        raise RenderError("tile_layout needs at least one camera image size")
    if isinstance(height, bool) or not isinstance(height, (int, np.integer)) or height < MIN_HEIGHT:
        raise RenderError(f"the tile height must be a whole number of pixels >= {MIN_HEIGHT}, got {height!r}")
    if any(w <= 0 or h <= 0 for w, h in sizes):
        raise RenderError(f"image sizes must be positive (width, height) pixels, got {sizes}")
    height = int(height)
    header = max(16, round(0.06 * height)) if header is None else int(header)
    scales = [height / h for _, h in sizes]
    # The rounding of PinholeCamera.scaled, so that a tile and its scaled camera agree.
    tiles = [(max(1, round(w * s)), max(1, round(h * s))) for (w, h), s in zip(sizes, scales, strict=True)]
    n = len(tiles)
    for n_rows in range(1, n + 1):
        per_row = math.ceil(n / n_rows)
        rows = [list(range(i, min(n, i + per_row))) for i in range(0, n, per_row)]
        widths = [sum(tiles[c][0] for c in row) for row in rows]
        if max(widths) <= max_width:
            break
    heights = [max(tiles[c][1] for c in row) for row in rows]
    width = _even(max(widths))
    origins: list[tuple[int, int]] = [(0, 0)] * n
    y = header
    for row, row_width, row_height in zip(rows, widths, heights, strict=True):
        x = (width - row_width) // 2
        for c in row:
            origins[c] = (x, y)
            x += tiles[c][0]
        y += row_height
    return TileLayout(tuple(scales), tuple(tiles), tuple(origins), header, (width, _even(y)))


# -- projection and drawing -----------------------------------------------------------------------------------


def project_to_tile(camera, points: np.ndarray, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) in a tile ``scale`` times the camera image, and a visibility mask (...).

    The points (..., 3, world metres) are projected at full resolution with the camera's distortion
    (:meth:`PinholeCamera.project`, identical to ``cv2.projectPoints``) and mapped into the tile with
    u' = s (u + 0.5) - 0.5.  A point is not visible when it is NaN, nearer than :data:`NEAR` to the
    camera, or so far off the optical axis (beyond 1.5 times the image corners) that the distortion
    polynomial is no longer trustworthy; visible points may still lie outside the tile.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[-1:] != (3,):
        raise ValueError(f"points must have shape (..., 3) in metres, got {pts.shape}")
    uv = np.full((*pts.shape[:-1], 2), np.nan)
    ok = np.isfinite(pts).all(axis=-1)
    if ok.any():
        p = pts[ok]
        cam = camera.world_to_camera(p)
        front = cam[:, 2] > NEAR
        xy = cam[:, :2] / np.where(front, cam[:, 2], 1.0)[:, None]
        front &= np.hypot(xy[:, 0], xy[:, 1]) <= 1.5 * _corner_radius(camera)
        projected = np.full((len(p), 2), np.nan)
        if front.any():
            projected[front] = camera.project(p[front])
        uv[ok] = projected
    uv = scale * (uv + 0.5) - 0.5
    return uv, np.isfinite(uv).all(axis=-1)


@functools.lru_cache(maxsize=64)
def _corner_radius(camera) -> float:
    """Largest undistorted normalised radius of the image corners."""
    w, h = camera.size
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    xy = camera.undistort_pixels(corners)
    return float(np.hypot(xy[:, 0], xy[:, 1]).max())


def _clip_segment(p: np.ndarray, q: np.ndarray, width: int, height: int, margin: float):
    """Liang-Barsky: the part of segment p-q inside the image rectangle grown by ``margin``, or None."""
    lo = np.array([-margin, -margin])
    hi = np.array([width - 1 + margin, height - 1 + margin])
    d = q - p
    t0, t1 = 0.0, 1.0
    for k in range(2):
        for num, den in ((p[k] - lo[k], -d[k]), (hi[k] - p[k], d[k])):
            if den == 0.0:
                if num < 0.0:
                    return None
                continue
            t = num / den
            if den < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
            if t0 > t1:
                return None
    return p + t0 * d, p + t1 * d


def _fixed(p: np.ndarray) -> tuple[int, int]:
    return round(float(p[0]) * (1 << _SHIFT)), round(float(p[1]) * (1 << _SHIFT))


def draw_skeleton(
    tile: np.ndarray,
    pixels: np.ndarray,
    visible: np.ndarray,
    thickness: int = 2,
    radius: int = 3,
    bone_colour: tuple[int, int, int] | None = None,
) -> np.ndarray:
    """Draw the 9-point skeleton (pixels (9, 2) in ``tile``) in place: bones, then joint dots over them.

    Each joint is a filled dot of ``radius`` px in its side's colour inside a one-pixel black ring; bones
    between two visible points are drawn, clipped to the tile, in the colour of their second point's side,
    or all in ``bone_colour`` when given (several skeletons told apart by their bones, the sides by the
    dots).  Returns ``tile``.
    """
    px = np.asarray(pixels, dtype=np.float64)
    vis = np.asarray(visible, dtype=bool)
    if px.shape != (len(SKELETON_NAMES), 2) or vis.shape != (len(SKELETON_NAMES),):
        raise ValueError(f"pixels must be (9, 2) and visible (9,), got {px.shape} and {vis.shape}")
    h, w = tile.shape[:2]
    margin = float(thickness + radius + 2)
    for a, b in SKELETON_EDGES:
        if not (vis[a] and vis[b]):
            continue
        clipped = _clip_segment(px[a], px[b], w, h, margin)
        if clipped is not None:
            p, q = _fixed(clipped[0]), _fixed(clipped[1])
            colour = SIDE_COLOURS[SKELETON_SIDES[b]] if bone_colour is None else bone_colour
            cv2.line(tile, p, q, colour, thickness, cv2.LINE_AA, _SHIFT)
    for i, side in enumerate(SKELETON_SIDES):
        p = px[i]
        if not vis[i] or not (-margin <= p[0] <= w - 1 + margin and -margin <= p[1] <= h - 1 + margin):
            continue
        centre = _fixed(p)
        cv2.circle(tile, centre, (radius + 1) << _SHIFT, (0, 0, 0), -1, cv2.LINE_AA, _SHIFT)
        cv2.circle(tile, centre, radius << _SHIFT, SIDE_COLOURS[side], -1, cv2.LINE_AA, _SHIFT)
    return tile


def draw_silhouette(
    tile: np.ndarray,
    mask: np.ndarray,
    bbox: tuple[int, int, int, int] | None = None,
    colour: tuple[int, int, int] = SILHOUETTE_COLOUR,
    fill_alpha: float = 0.2,
    line_alpha: float = 0.85,
    thickness: int = 2,
) -> np.ndarray:
    """Blend the silhouette ``mask`` (H, W, nonzero inside) into ``tile`` in place: a light fill and its outline.

    ``bbox`` (x0, y0, x1, y1, half-open), when given, bounds the nonzero pixels and limits the work to it.
    Returns ``tile``.
    """
    h, w = tile.shape[:2]
    if mask.shape != (h, w):
        raise ValueError(f"mask must have the tile's shape {(h, w)}, got {mask.shape}")
    x0, y0, x1, y1 = (0, 0, w, h) if bbox is None else bbox
    if x1 <= x0 or y1 <= y0:
        return tile
    g = thickness + 1
    x0, y0, x1, y1 = max(0, x0 - g), max(0, y0 - g), min(w, x1 + g), min(h, y1 + g)
    sub = tile[y0:y1, x0:x1]
    m = np.ascontiguousarray(mask[y0:y1, x0:x1] > 0)
    if not m.any():
        return tile
    inside = sub[m].astype(np.float32)
    sub[m] = np.clip(inside + fill_alpha * (np.float32(colour) - inside) + 0.5, 0, 255).astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    lines = sub.copy()
    cv2.drawContours(lines, contours, -1, colour, thickness, cv2.LINE_AA)
    sub[...] = cv2.addWeighted(lines, line_alpha, sub, 1.0 - line_alpha, 0.0)
    return tile


def draw_text(
    image: np.ndarray,
    segments: Sequence[tuple[str, tuple[int, int, int]]],
    origin: tuple[int, int],
    font_scale: float,
    gap: str = "   ",
) -> np.ndarray:
    """Write coloured text ``segments`` in one line, top-left at ``origin``, on a dark translucent box."""
    thickness = max(1, round(2 * font_scale))
    text = gap.join(s for s, _ in segments)
    (tw, th), base = cv2.getTextSize(text, _FONT, font_scale, thickness)
    pad = max(2, round(4 * font_scale))
    x, y = origin
    hgt, wid = image.shape[:2]
    bx0, by0, bx1, by1 = max(0, x), max(0, y), min(wid, x + tw + 2 * pad), min(hgt, y + th + base + 2 * pad)
    if bx1 > bx0 and by1 > by0:
        image[by0:by1, bx0:bx1] = (image[by0:by1, bx0:bx1] * 0.45).astype(np.uint8)
    cx = x + pad
    baseline = y + pad + th
    for i, (s, colour) in enumerate(segments):
        piece = s + (gap if i < len(segments) - 1 else "")
        cv2.putText(image, piece, (cx, baseline), _FONT, font_scale, colour, thickness, cv2.LINE_AA)
        cx += cv2.getTextSize(piece, _FONT, font_scale, thickness)[0][0]
    return image


def resize_to_tile(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` resized to ``size`` (w, h): area averaging when shrinking, bilinear when enlarging; a copy."""
    h, w = image.shape[:2]
    if (w, h) == tuple(size):
        return image.copy()
    shrink = size[0] * size[1] < w * h
    return cv2.resize(image, tuple(size), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def compose(
    tiles: Sequence[np.ndarray],
    layout: TileLayout,
    header: Sequence[tuple[str, tuple[int, int, int]]] = (),
) -> np.ndarray:
    """The frame (H, W, 3) of ``layout.size``: ``tiles`` at their origins, ``header`` text in the top band."""
    if len(tiles) != layout.n_tiles:
        raise ValueError(f"need {layout.n_tiles} tiles for this layout, got {len(tiles)}")
    width, height = layout.size
    frame = np.zeros((height, width, 3), dtype=np.uint8)
    for tile, (x, y), (tw, th) in zip(tiles, layout.origins, layout.tile_sizes, strict=True):
        if tile.shape[:2] != (th, tw):
            raise ValueError(f"a tile is {tile.shape[1]}x{tile.shape[0]} but the layout wants {tw}x{th}")
        frame[y : y + th, x : x + tw] = tile
    if header:
        fs = layout.font_scale
        thickness = max(1, round(2 * fs))
        (_, th), base = cv2.getTextSize("Ag", _FONT, fs, thickness)
        top = max(0, (layout.header - th - base - 2 * max(2, round(4 * fs))) // 2)
        draw_text(frame, header, (max(2, round(6 * fs)), top), fs)
    return frame


# -- the model's silhouettes -----------------------------------------------------------------------------------


class SilhouetteRenderer:
    """Per-camera silhouette masks of body poses, rendered at each camera's own resolution.

    ``cameras`` are the (tile-scaled) pinhole cameras to render into; the masks returned by :meth:`render`
    live in buffers reused by the next call.
    """

    def __init__(self, model, cameras: Sequence, mesh_resolution: tuple[int, int] = (16, 24)):
        from mvpose.render.body_mesh import BodyMesh

        self.model = model
        self.cameras = list(cameras)
        self.mesh = BodyMesh.from_model(model, *mesh_resolution)
        self._renderings: list = [None] * len(self.cameras)
        self._union = [np.zeros((c.height, c.width), dtype=np.uint8) for c in self.cameras]

    def render(self, poses: np.ndarray, roots: np.ndarray) -> list[tuple[np.ndarray, tuple[int, int, int, int]]]:
        """(mask, bbox) per camera of the union of the bodies in ``poses`` (K, 13) rad at ``roots`` (K, 3) m.

        Rows with a NaN are skipped; with no pose left every mask is empty and every bbox (0, 0, 0, 0).
        """
        from mvpose.body.kinematics import forward_kinematics
        from mvpose.render.rasterize import render_silhouette

        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 13)
        roots = np.asarray(roots, dtype=np.float64).reshape(-1, 3)
        good = np.isfinite(poses).all(axis=1) & np.isfinite(roots).all(axis=1)
        if not good.any():
            return [(u[:0, :0], (0, 0, 0, 0)) for u in self._union]
        transforms = forward_kinematics(self.model, poses[good], roots[good]).part_transforms
        out = []
        for c, camera in enumerate(self.cameras):
            if len(transforms) == 1:
                r = render_silhouette(self.mesh, transforms[0], camera, out=self._renderings[c])
                self._renderings[c] = r
                out.append((r.mask, r.bbox))
                continue
            union = self._union[c]
            union[...] = 0
            box = [camera.width, camera.height, 0, 0]
            for T in transforms:
                r = render_silhouette(self.mesh, T, camera, out=self._renderings[c])
                self._renderings[c] = r
                x0, y0, x1, y1 = r.bbox
                if x1 > x0 and y1 > y0:
                    np.maximum(union[y0:y1, x0:x1], r.mask[y0:y1, x0:x1], out=union[y0:y1, x0:x1])
                    box = [min(box[0], x0), min(box[1], y0), max(box[2], x1), max(box[3], y1)]
            out.append((union, tuple(box) if box[2] > box[0] else (0, 0, 0, 0)))
        return out


class OverlayDrawer:
    """Draws one composed overlay frame per call: every camera view with the model, side by side.

    ``cameras``: the full-resolution pinhole cameras of the images; ``model``: the
    :class:`~mvpose.body.body_model.BodyModel` whose silhouette is drawn (``None``: skeleton only);
    ``height``: tile height in px; ``max_width``: widest frame before the tiles wrap into rows.
    """

    def __init__(self, cameras: Sequence, model=None, height: int = 540, max_width: int = MAX_WIDTH):
        self.cameras = list(cameras)
        self.layout = tile_layout([c.size for c in self.cameras], height, max_width)
        self.tile_cameras = [c.scaled(s) for c, s in zip(self.cameras, self.layout.scales, strict=True)]
        for cam, size in zip(self.tile_cameras, self.layout.tile_sizes, strict=True):
            if tuple(cam.size) != tuple(size):  # same rounding rule on both sides; kept as a guard
                raise RenderError(f"camera {cam.name}: scaled size {cam.size} differs from its tile {size}")
        self.silhouettes = SilhouetteRenderer(model, self.tile_cameras) if model is not None else None
        self.thickness = max(1, round(self.layout.tile_sizes[0][1] / 270))
        self.radius = max(2, round(self.layout.tile_sizes[0][1] / 150))

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the frames :meth:`draw` returns."""
        return self.layout.size

    def draw(
        self,
        images: Sequence[np.ndarray],
        keypoints: np.ndarray | None = None,
        poses: np.ndarray | None = None,
        roots: np.ndarray | None = None,
        header: Sequence[tuple[str, tuple[int, int, int]]] = (),
    ) -> np.ndarray:
        """The overlay frame of one frame set.

        ``images``: one BGR image per camera at the camera's size; ``keypoints``: (K, 8, 3) keypoints B of
        the K bodies to draw (world m; ``None`` or K = 0: none); ``poses`` (K, 13) rad and ``roots`` (K, 3) m:
        their model poses for the silhouettes (``None``: no silhouette); ``header``: text segments
        (text, BGR colour) for the top band.
        """
        if len(images) != len(self.cameras):
            raise RenderError(f"got {len(images)} images for {len(self.cameras)} cameras")
        for image, camera in zip(images, self.cameras, strict=True):
            if image.shape[:2] != (camera.height, camera.width) or image.ndim != 3:
                raise RenderError(
                    f"camera {camera.name}: image is {image.shape[1]}x{image.shape[0]} but the camera is "
                    f"{camera.width}x{camera.height}; the images do not belong to these cameras"
                )
        masks = None
        if self.silhouettes is not None and poses is not None and roots is not None and len(poses):
            masks = self.silhouettes.render(poses, roots)
        skeletons = None
        if keypoints is not None and len(keypoints):
            skeletons = skeleton_points(np.asarray(keypoints, dtype=np.float64).reshape(-1, 8, 3))
        tiles = []
        for c, (image, camera, scale, size) in enumerate(
            zip(images, self.cameras, self.layout.scales, self.layout.tile_sizes, strict=True)
        ):
            tile = resize_to_tile(image, size)
            if masks is not None and masks[c][0].size:
                draw_silhouette(tile, masks[c][0], masks[c][1], thickness=self.thickness)
            if skeletons is not None:
                for skeleton in skeletons:
                    uv, vis = project_to_tile(camera, skeleton, scale)
                    draw_skeleton(tile, uv, vis, self.thickness, self.radius)
            draw_text(tile, [(camera.name, TEXT_COLOUR)], (0, 0), 0.8 * self.layout.font_scale)
            tiles.append(tile)
        return compose(tiles, self.layout, header)
