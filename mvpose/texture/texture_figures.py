"""Figures of the texture model (§3.8): the textured body (Fig. 7 form) and the adaptation over time (Fig. 8 form).

Colours are shown non-normalised, as in the paper's figures: a normalised
(r, g, b) is multiplied back by a luminance L (by default the model's mean
scene luminance over its acquisitions, :attr:`TextureModel.display_luminance`)
and clipped to 0..255.  Untextured texels are white.  PNGs are written with
OpenCV (BGR); every function also returns the image it drew.

* :func:`render_textured_body` draws the body of one pose into a camera: the
  renderer's part labels and depth give, per pixel, the surface point in the
  part's frame, whose superquadric angles pick the texel
  (:meth:`TextureLayout.texel_of_local_points`); a mild Lambertian term
  (``shading``) makes the shape readable.
* :func:`textured_body_views` / :func:`write_textured_body_figure` draw it from
  a few viewpoints around the body (azimuths relative to the way the torso
  faces, 0° = front), side by side (Fig. 7).
* :func:`progression_image` / :func:`write_progression_figure` draw the per-part
  mean maps of several snapshots of the model, one row per frame (Fig. 8).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from mvpose.body.kinematics import forward_kinematics
from mvpose.body.superquadric import inside_outside_gradient
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import MvposeError
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.rasterize import render_silhouette
from mvpose.texture.texture_model import TextureModel

#: Mesh resolution (n_u, n_v per part) of the figure renders (smooth outlines).
FIGURE_MESH_RESOLUTION = (32, 48)
#: Background grey (BGR) of the body views, dark enough for the white untextured parts to show.
BACKGROUND_BGR = (70, 70, 70)
_UNTEXTURED = 255.0


def _display_bgr(rgb: np.ndarray, luminance: float) -> np.ndarray:
    """Normalised (..., 3) RGB (NaN = untextured) -> float BGR 0..255 (white where untextured)."""
    out = np.clip(np.asarray(rgb, dtype=np.float64)[..., ::-1] * luminance, 0.0, 255.0)
    return np.where(np.isnan(out), _UNTEXTURED, out)


def _luminance(value, model: TextureModel | None) -> float:
    lum = (model.display_luminance if model is not None else 3 * 128.0) if value is None else float(value)
    if not (math.isfinite(lum) and lum > 0.0):
        raise MvposeError(f"display luminance must be a positive number, got {value!r}")
    return lum


def view_camera(
    root,
    heading: float,
    azimuth_deg: float,
    *,
    distance_m: float = 3.0,
    elevation_deg: float = 10.0,
    size: tuple[int, int] = (240, 320),
    focal_px: float | None = None,
    name: str = "view",
) -> PinholeCamera:
    """A distortion-free PinholeCamera looking at ``root`` (world m) from ``azimuth_deg`` about the torso heading.

    ``heading`` (rad) is the way the torso faces (ψt); azimuth 0 looks at the front, 90 from the body's left.
    The default focal length frames a 1.2 m tall upper body in the image height.
    """
    w, h = (int(s) for s in size)
    f = float(focal_px) if focal_px is not None else 0.85 * h * distance_m / 1.2
    az = heading + math.radians(azimuth_deg)
    el = math.radians(elevation_deg)
    target = np.asarray(root, dtype=np.float64).reshape(3)
    centre = target + distance_m * np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)])
    fwd = (target - centre) / np.linalg.norm(target - centre)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    R = np.stack([right, down, fwd])
    K = np.array([[f, 0.0, 0.5 * (w - 1)], [0.0, f, 0.5 * (h - 1)], [0.0, 0.0, 1.0]])
    return PinholeCamera(name, (w, h), K, np.zeros(5), R, -R @ centre)


def render_textured_body(
    texture_model: TextureModel,
    pose,
    root,
    camera: PinholeCamera,
    *,
    luminance: float | None = None,
    shading: float = 0.3,
    background=BACKGROUND_BGR,
    mesh: BodyMesh | None = None,
) -> np.ndarray:
    """(H, W, 3) uint8 BGR image of the body in ``pose`` (13,) rad at ``root`` (3,) m, textured by the model's means.

    ``shading`` in [0, 1]: weight of the Lambertian term (colour · (1 − s + s |cos|), light at the camera).
    """
    if not 0.0 <= float(shading) <= 1.0:
        raise MvposeError(f"shading must lie in [0, 1], got {shading}")
    lum = _luminance(luminance, texture_model)
    model = texture_model.model
    layout = texture_model.layout
    if mesh is None:
        mesh = BodyMesh.from_model(model, *FIGURE_MESH_RESOLUTION)
    transforms = forward_kinematics(model, np.reshape(pose, (1, 13)), np.reshape(root, (1, 3))).part_transforms[0]
    ren = render_silhouette(mesh, transforms, camera)
    img = np.empty((camera.height, camera.width, 3), dtype=np.float64)
    img[:] = np.asarray(background, dtype=np.float64)
    rows, cols = np.nonzero(ren.labels >= 0)
    if rows.size == 0:
        return img.astype(np.uint8)
    z = ren.depth[rows, cols].astype(np.float64)
    xy = camera.undistort_pixels(np.stack([cols, rows], axis=1).astype(np.float64))
    world = (np.column_stack([xy * z[:, None], z]) - camera.t) @ camera.R
    colour = np.empty((rows.size, 3))
    labels = ren.labels[rows, cols]
    mean_bgr = _display_bgr(np.where(texture_model.textured[:, None], texture_model.mean, np.nan), lum)
    for b in np.unique(labels):
        sel = labels == b
        T = transforms[b]
        local = (world[sel] - T[:3, 3]) @ T[:3, :3]
        colour[sel] = mean_bgr[layout.texel_of_local_points(int(b), local)]
        if shading > 0.0:
            grad = inside_outside_gradient(layout.sq_params[b], local) @ T[:3, :3].T
            view = camera.centre - world[sel]
            cos = np.abs(np.sum(grad * view, axis=1)) / np.maximum(
                np.linalg.norm(grad, axis=1) * np.linalg.norm(view, axis=1), 1e-12
            )
            colour[sel] *= (1.0 - shading + shading * cos)[:, None]
    img[rows, cols] = colour
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def textured_body_views(
    texture_model: TextureModel,
    pose,
    root,
    *,
    azimuths_deg: Sequence[float] = (0.0, 90.0, 180.0, 270.0),
    size: tuple[int, int] = (240, 320),
    distance_m: float = 3.0,
    elevation_deg: float = 10.0,
    luminance: float | None = None,
    shading: float = 0.3,
) -> list[np.ndarray]:
    """The textured body seen from each azimuth (deg, about the torso heading; 0 = front): BGR uint8 images."""
    if len(azimuths_deg) == 0:
        raise MvposeError("give at least one viewpoint azimuth (degrees)")
    pose = np.asarray(pose, dtype=np.float64).reshape(13)
    root = np.asarray(root, dtype=np.float64).reshape(3)
    mesh = BodyMesh.from_model(texture_model.model, *FIGURE_MESH_RESOLUTION)
    views = []
    for az in azimuths_deg:
        cam = view_camera(
            root, float(pose[2]), float(az), distance_m=distance_m, elevation_deg=elevation_deg, size=size
        )
        views.append(
            render_textured_body(texture_model, pose, root, cam, luminance=luminance, shading=shading, mesh=mesh)
        )
    return views


def _write_png(path, image: np.ndarray) -> Path:
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise MvposeError(f"figure path must end in .png, got {p}")
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), image):
        raise MvposeError(f"could not write the figure {p} (is the folder writeable?)")
    return p


def write_textured_body_figure(
    path, texture_model: TextureModel, pose, root, *, gap_px: int = 4, **views
) -> np.ndarray:
    """Fig. 7 form: the textured body from several viewpoints side by side, written to ``path`` (PNG).

    ``views`` : keyword arguments of :func:`textured_body_views`.  Returns the BGR image written.
    """
    imgs = textured_body_views(texture_model, pose, root, **views)
    h = imgs[0].shape[0]
    gap = np.full((h, int(gap_px), 3), 255, dtype=np.uint8)
    parts = []
    for i, im in enumerate(imgs):
        if i:
            parts.append(gap)
        parts.append(im)
    figure = np.concatenate(parts, axis=1)
    _write_png(path, figure)
    return figure


def _snapshot_maps(snapshot) -> tuple[dict[str, np.ndarray], TextureModel | None]:
    if isinstance(snapshot, TextureModel):
        return snapshot.mean_maps(), snapshot
    if isinstance(snapshot, Mapping):
        return {k: np.asarray(v, dtype=np.float64) for k, v in snapshot.items()}, None
    raise MvposeError(f"a snapshot must be a TextureModel or a mapping part -> mean map, got {type(snapshot).__name__}")


def progression_image(
    snapshots: Sequence[tuple[int, object]],
    *,
    part_names: Sequence[str] | None = None,
    luminance: float | None = None,
    texel_px: int = 4,
    gap_px: int = 6,
    label_px: int = 70,
) -> np.ndarray:
    """Fig. 8 form: one row per snapshot (frame, TextureModel or {part: (R, R, 3) mean map}), the part maps in a row.

    Each texel is a ``texel_px`` square (so the maps keep their relative resolution); the frame number is
    written at the left of its row.  ``luminance`` : display L (default: the first TextureModel snapshot's).
    Returns a BGR uint8 image on a white background.
    """
    if len(snapshots) == 0:
        raise MvposeError("give at least one (frame, model) snapshot")
    s = int(texel_px)
    if s < 1:
        raise MvposeError(f"texel_px must be >= 1, got {texel_px}")
    rows = []
    first_model = None
    for frame, snap in snapshots:
        maps, tm = _snapshot_maps(snap)
        first_model = first_model or tm
        rows.append((int(frame), maps))
    lum = _luminance(luminance, first_model)
    names = list(part_names) if part_names is not None else list(rows[0][1])
    for frame, maps in rows:
        for name in names:
            m = maps.get(name)
            if m is None or m.ndim != 3 or m.shape[2] != 3 or m.shape[0] != m.shape[1]:
                raise MvposeError(f"snapshot of frame {frame}: part {name!r} needs an (R, R, 3) mean map")
    sides = [max(maps[name].shape[0] for _, maps in rows) * s for name in names]
    row_h = max(sides) + 2 * gap_px
    width = label_px + sum(sides) + gap_px * (len(names) + 1)
    canvas = np.full((row_h * len(rows), width, 3), 255, dtype=np.uint8)
    for r, (frame, maps) in enumerate(rows):
        y0 = r * row_h + gap_px
        cv2.putText(canvas, f"{frame}", (6, y0 + 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        x = label_px + gap_px
        for name, side in zip(names, sides, strict=True):
            tile = _display_bgr(maps[name], lum)
            k = max(1, side // tile.shape[0])
            tile = np.repeat(np.repeat(tile, k, axis=0), k, axis=1)
            canvas[y0 : y0 + tile.shape[0], x : x + tile.shape[1]] = np.clip(np.rint(tile), 0, 255).astype(np.uint8)
            cv2.rectangle(canvas, (x - 1, y0 - 1), (x + tile.shape[1], y0 + tile.shape[0]), (160, 160, 160), 1)
            x += side + gap_px
    return canvas


def write_progression_figure(path, snapshots: Sequence[tuple[int, object]], **kw) -> np.ndarray:
    """Write :func:`progression_image` of ``snapshots`` to ``path`` (PNG); returns the image."""
    image = progression_image(snapshots, **kw)
    _write_png(path, image)
    return image
