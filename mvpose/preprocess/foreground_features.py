"""Cleaned foreground masks, regions of interest, image scales, edge and distance images (§3.3, Fig. 3).

The subject blob's voxels above ``h_torso`` are re-projected into every
camera (each voxel a disc of radius ``0.6 * voxel_size * f / depth`` px,
which covers the projected cube) and intersected with that camera's
segmentation mask: the improved foreground mask of Fig. 3, third row, free of
shadows, distractors and other blobs.  The voxel data also give, per camera,
the region of interest (the blob's projected bounding box plus a margin) and
the image scale, pixels per metre at the blob's depth (``f / depth``, full
resolution).  The 2D pose exemplars are generated at a fixed library scale
(px/m), so each camera's features are produced at ``factor = library_scale /
image_scale`` times the full resolution: the cleaned mask, its silhouette
edges (:func:`mvpose.render.edges.silhouette_edges`) and their distance
transform (:func:`mvpose.render.edges.distance_transform`), all inside the ROI
only.  ``CameraFeatures.camera`` is the full camera scaled by ``factor``;
ROI pixel (r, c) is that camera's pixel (x0 + c, y0 + r).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.cameras.upright_view import transfer_pixels, upright_view
from mvpose.preprocess import _carving_kernels as _k
from mvpose.preprocess.background_model import SequenceBackground
from mvpose.preprocess.blobs import Blob, BlobCriteria, SubjectTrack, find_blobs, select_subject
from mvpose.preprocess.frame_health import FrameHealth, HealthLimits, frame_health
from mvpose.preprocess.volume_carving import VOXEL_DISC, VolumeCarver, VoxelGrid, reproject_voxels, view_centre
from mvpose.render.edges import distance_transform, silhouette_edges


def grid_read_mask(grid: VoxelGrid, camera: PinholeCamera) -> np.ndarray:
    """uint8 mask (255 = read) of the pixels of ``camera``'s segmentation that carving and the features can read.

    ``camera`` is the segmentation's (processing-size) camera.  Carving reads the pixel of each voxel centre;
    :func:`camera_features` reads, for a blob's voxels, the pixels nearest to the points of their discs
    (:func:`reproject_voxels` at the library scale, resampled to this size).  Every blob voxel is a grid voxel,
    so the union of every grid voxel's disc, grown by 2 px for the resampling (a sampled pixel's centre lies
    within 0.71 px of its point) and the clipping at the border, holds every pixel either reads.  A disc
    wider than 64 px (a voxel within centimetres of the camera) makes the whole image read.
    """
    w, h = camera.size
    centres = grid.centres()
    depth = camera.depth(centres)
    front = depth > 1e-3
    uv = np.ascontiguousarray(camera.project(centres[front]))
    radius = np.ascontiguousarray(VOXEL_DISC * grid.voxel_size * camera.fx / depth[front])
    reach = np.zeros((h, w), np.int64)
    _k.disc_reach_image(uv, radius, 2, reach)
    read = np.zeros((h, w), np.uint8)
    if reach.max() > 64:
        read[:] = 255
        return read
    for r in np.unique(reach[reach > 0]):
        y, x = np.mgrid[-r : r + 1, -r : r + 1]
        read |= cv2.dilate((reach == r).astype(np.uint8), (x * x + y * y <= r * r).astype(np.uint8)) * np.uint8(255)
    return read


@dataclass(frozen=True, eq=False)
class CameraFeatures:
    """Matching features of one camera at the library scale (arrays cover ``roi`` only).

    mask : uint8 cleaned foreground (255 = subject); edges : uint8 silhouette
    edges (255); dt : float32 distance (px) to the nearest edge pixel;
    image : BGR uint8 input image; roi : (x0, y0, x1, y1) half-open box in
    ``camera``'s pixels; roi_full : the same box in full-resolution pixels
    (rounded outwards); image_scale : px/m at the blob's depth at full
    resolution; factor : ``library_scale / image_scale``, the size of these
    images relative to full resolution; camera : the full-resolution camera
    scaled by ``factor``; depth : camera z (m) of the blob's upper-body centroid.
    """

    name: str
    mask: np.ndarray
    edges: np.ndarray
    dt: np.ndarray
    image: np.ndarray
    roi: tuple[int, int, int, int]
    roi_full: tuple[int, int, int, int]
    image_scale: float
    factor: float
    camera: PinholeCamera
    depth: float
    full_camera: PinholeCamera | None = None

    @property
    def upright(self) -> bool:
        """True when ``camera`` is an upright view (:mod:`mvpose.cameras.upright_view`) of ``full_camera``."""
        return self.full_camera is not None

    def to_full(self, pixels: np.ndarray) -> np.ndarray:
        """ROI pixel coordinates (..., 2) (x = column, y = row) -> full-resolution pixels."""
        p = np.asarray(pixels, dtype=np.float64) + np.array(self.roi[:2], dtype=np.float64)
        if self.full_camera is not None:
            return transfer_pixels(self.camera, self.full_camera, p.reshape(-1, 2)).reshape(p.shape)
        return (p + 0.5) / self.factor - 0.5

    def from_full(self, pixels: np.ndarray) -> np.ndarray:
        """Full-resolution pixels (..., 2) -> pixels of ``camera`` (not ROI-relative); inverse of
        :meth:`to_full` plus the ROI origin."""
        p = np.asarray(pixels, dtype=np.float64)
        if self.full_camera is not None:
            return transfer_pixels(self.full_camera, self.camera, p.reshape(-1, 2)).reshape(p.shape)
        return (p + 0.5) * self.factor - 0.5


@dataclass(frozen=True, eq=False)
class FrameFeatures:
    """Pre-processing result of one frame set.

    ``cameras`` holds one :class:`CameraFeatures` per camera that sees the
    subject (``None`` for the others, and all ``None`` when no subject blob
    was found); ``segmentation`` the processing-size masks of every camera;
    ``blobs`` all accepted blobs; ``subject`` the selected one or ``None``;
    ``timings`` seconds per stage; ``health`` the plausibility of the frame's pre-processing
    (:mod:`mvpose.preprocess.frame_health`; ``health.ok`` False: the footage may have defeated it).
    """

    frame: int
    cameras: list[CameraFeatures | None]
    segmentation: list[np.ndarray]
    occupancy: np.ndarray
    blobs: list[Blob]
    subject: Blob | None
    timings: dict[str, float] = field(default_factory=dict)
    health: FrameHealth | None = None

    @property
    def found(self) -> bool:
        return self.subject is not None


#: Margin (px) of an upright view's image around the features' ROI: room for the render region of rendering
#: verification (``render_pad_px``) and for the local optimisation's contours beyond the ROI.
UPRIGHT_MARGIN_PX = 24


def camera_features(
    name: str,
    image: np.ndarray,
    segmentation: np.ndarray,
    seg_camera: PinholeCamera,
    camera: PinholeCamera,
    points: np.ndarray,
    voxel_size: float,
    library_scale: float,
    margin_m: float = 0.15,
    upright: bool = False,
) -> CameraFeatures | None:
    """Features of one camera from the subject's upper voxels ``points`` (M, 3); ``None`` when out of view.

    ``upright`` True: the features are made in the upright view of ``camera`` towards the voxels' centre
    (:func:`mvpose.cameras.upright_view.upright_view`: no distortion, the world vertical upright, the centre
    on the optical axis, library scale at the centre's distance), so that they look like the library's
    exemplars whatever the camera's roll and pitch; False: in ``camera`` itself, scaled to the library scale.
    """
    centre = points.mean(axis=0)
    depth = float(camera.depth(centre[None])[0])
    if depth <= 0.1:
        return None
    image_scale = camera.fx / depth
    factor = library_scale / image_scale
    front = points[camera.depth(points) > 0.05]
    if len(front) == 0:
        return None
    pad = margin_m * library_scale
    if upright:
        probe = upright_view(camera, centre, library_scale)
        uv = probe.project(front) + np.asarray(probe.K[:2, 2])
        bx0 = int(np.floor(uv[:, 0].min() - pad))
        by0 = int(np.floor(uv[:, 1].min() - pad))
        bx1 = int(np.ceil(uv[:, 0].max() + pad)) + 1
        by1 = int(np.ceil(uv[:, 1].max() + pad)) + 1
        m = UPRIGHT_MARGIN_PX
        cam_s = upright_view(camera, centre, library_scale, (bx0 - m, by0 - m, bx1 + m, by1 + m))
        x0, y0, x1, y1 = m, m, m + bx1 - bx0, m + by1 - by0
        depth_s = float(cam_s.depth(centre[None])[0])
    else:
        cam_s = camera.scaled(factor)
        uv = cam_s.project(front)
        x0 = max(0, int(np.floor(uv[:, 0].min() - pad)))
        y0 = max(0, int(np.floor(uv[:, 1].min() - pad)))
        x1 = min(cam_s.width, int(np.ceil(uv[:, 0].max() + pad)) + 1)
        y1 = min(cam_s.height, int(np.ceil(uv[:, 1].max() + pad)) + 1)
        depth_s = depth
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    roi = (x0, y0, x1, y1)
    cover = reproject_voxels(points, voxel_size, cam_s, roi)
    g = seg_camera.width / camera.width  # processing factor of this camera
    if upright:
        # Each ROI pixel centre's ray, into the processing image (lens distortion included): nearest pixel.
        jj, ii = np.meshgrid(np.arange(x0, x1, dtype=np.float64), np.arange(y0, y1, dtype=np.float64))
        px = transfer_pixels(cam_s, seg_camera, np.stack([jj.ravel(), ii.ravel()], axis=1))
        cols = np.clip(np.floor(px[:, 0] + 0.5), 0, seg_camera.width - 1).astype(np.intp)
        rows = np.clip(np.floor(px[:, 1] + 0.5), 0, seg_camera.height - 1).astype(np.intp)
        seg = segmentation[rows, cols].reshape(y1 - y0, x1 - x0)
    else:
        # Segmentation (processing size) resampled into the ROI at the matching scale: map each ROI
        # pixel centre to the processing image (pixel-centre rule) and sample the nearest pixel.
        sx = g / factor
        cols = np.clip(np.floor((np.arange(x0, x1) + 0.5) * sx), 0, seg_camera.width - 1).astype(np.intp)
        rows = np.clip(np.floor((np.arange(y0, y1) + 0.5) * sx), 0, seg_camera.height - 1).astype(np.intp)
        seg = segmentation[np.ix_(rows, cols)]
    mask = np.where((cover != 0) & (seg != 0), np.uint8(255), np.uint8(0))
    edges = silhouette_edges(mask)
    dt = distance_transform(edges)
    if upright:
        corners = transfer_pixels(
            cam_s, camera, np.array([[x0, y0], [x1 - 1, y0], [x0, y1 - 1], [x1 - 1, y1 - 1]], dtype=np.float64)
        )
        lo = np.floor(corners.min(axis=0)).astype(int)
        hi = np.ceil(corners.max(axis=0)).astype(int) + 1
        full = (int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1]))
    else:
        full = (
            int(np.floor((x0 + 0.5) / factor - 0.5)),
            int(np.floor((y0 + 0.5) / factor - 0.5)),
            int(np.ceil((x1 - 0.5) / factor - 0.5)) + 1,
            int(np.ceil((y1 - 0.5) / factor - 0.5)) + 1,
        )
    full = (max(0, full[0]), max(0, full[1]), min(camera.width, full[2]), min(camera.height, full[3]))
    if upright:
        # The colour image resampled into the ROI through the same rays (bilinear).
        jj, ii = np.meshgrid(np.arange(x0, x1, dtype=np.float64), np.arange(y0, y1, dtype=np.float64))
        pf = transfer_pixels(cam_s, camera, np.stack([jj.ravel(), ii.ravel()], axis=1)).astype(np.float32)
        map_x = pf[:, 0].reshape(y1 - y0, x1 - x0)
        map_y = pf[:, 1].reshape(y1 - y0, x1 - x0)
        scaled = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return CameraFeatures(name, mask, edges, dt, scaled, roi, full, image_scale, factor, cam_s, depth_s, camera)
    crop = image[full[1] : full[3], full[0] : full[2]]
    # The crop, resized so that its pixels line up with the ROI of the scaled camera.
    M = np.array([[factor, 0.0, 0.5 * factor - 0.5 + factor * full[0] - x0], [0.0, factor, 0.0]])
    M[1, 2] = 0.5 * factor - 0.5 + factor * full[1] - y0
    scaled = cv2.warpAffine(crop, M, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return CameraFeatures(name, mask, edges, dt, scaled, roi, full, image_scale, factor, cam_s, depth)


class Preprocessor:
    """Stateful §3.3 pre-processing of a sequence: segmentation, carving, blobs, subject, features.

    Keeps the subject's previous ground position as the tracking prior of
    :func:`mvpose.preprocess.blobs.select_subject`; ``gate_m`` defaults to
    ``max_speed`` (m/s) over one frame plus 0.3 m.  ``consistent_subject``: select by
    :class:`~mvpose.preprocess.blobs.SubjectTrack` instead (size, height and position consistent over time,
    the first pick near where the cameras look).  ``health_limits``: those of each frame's health record.
    """

    def __init__(
        self,
        background: SequenceBackground,
        cameras: list[PinholeCamera],
        library_scale: float,
        grid: VoxelGrid | None = None,
        voxel_size: float = 0.04,
        criteria: BlobCriteria | None = None,
        min_views: int = 2,
        max_misses: int | None = None,
        frame_rate: float = 25.0,
        max_speed: float = 3.0,
        upright: bool = False,
        consistent_subject: bool = False,
        health_limits: HealthLimits | None = None,
    ):
        if not library_scale > 0:
            raise ValueError(f"library_scale must be > 0 px/m, got {library_scale}")
        self.background = background
        self.cameras = list(cameras)
        self.library_scale = float(library_scale)
        self.grid = grid or VoxelGrid.from_cameras(background.cameras, voxel_size=voxel_size)
        self.carver = VolumeCarver(self.grid, background.cameras, min_views=min_views, max_misses=max_misses)
        # The mixture segments only the pixels carving and the features can read (exact: the rest are never read).
        background.restrict_to([grid_read_mask(self.grid, cam) for cam in background.cameras])
        self.criteria = criteria or BlobCriteria()
        self.upright = bool(upright)
        self.gate_m = max_speed / frame_rate + 0.3
        self.prior_xy: np.ndarray | None = None
        self.track = None
        if consistent_subject:
            self.track = SubjectTrack(
                centre_xy=view_centre(background.cameras)[:2], gate_m=self.gate_m, criteria=self.criteria
            )
        self.health_limits = health_limits or HealthLimits()
        #: Per camera the subject's reprojected voxels of the last frame (dilated): not learned as background.
        self.protect: list[np.ndarray] | None = None
        #: Frames processed ahead (:meth:`process_ahead`), handed out by :meth:`process` when they come.
        self._ahead: dict[int, FrameFeatures] = {}

    @classmethod
    def from_sequence(
        cls,
        seq,
        library_scale: float,
        use_plates: bool | None = None,
        segmentation=None,
        n_threads: int = 1,
        **kwargs,
    ) -> Preprocessor:
        """A pre-processor for an opened sequence (plates when it has them, else the two-pass model).

        ``segmentation``: a :class:`~mvpose.preprocess.background_model.SegmentationConfig` (default settings
        when None); ``n_threads``: the cameras' background models built side by side, and segmented so per
        frame (the same results).
        """
        background = SequenceBackground.from_sequence(seq, segmentation, use_plates=use_plates, n_threads=n_threads)
        kwargs.setdefault("frame_rate", seq.frame_rate)
        return cls(background, seq.cameras, library_scale, **kwargs)

    @property
    def frames_ahead(self) -> tuple[int, ...]:
        """The frames :meth:`process_ahead` did that :meth:`process` has not handed out yet."""
        return tuple(self._ahead)

    def process_ahead(self, frames) -> list[FrameFeatures]:
        """Pre-process ``frames`` ((frame, images) pairs, in order) now and keep their results: :meth:`process`
        returns them, unchanged, when it is asked for those frames, so a run that starts with them gives what it
        gives without this look ahead (mvpose.estimate.preprocess_choice probes a run's first frames so)."""
        if self._ahead:
            raise ValueError(f"frames {sorted(self._ahead)} were pre-processed ahead already and not handed out")
        results = {}
        for frame, images in frames:
            results[int(frame)] = self.process(frame, images)
        self._ahead = dict(results)
        return list(results.values())

    def process(self, frame: int, images: list[np.ndarray]) -> FrameFeatures:
        """Pre-process one frame set and update the tracking prior (frames in order, each once; a frame
        :meth:`process_ahead` did comes back as it was then, and must be asked for before any later frame)."""
        if self._ahead:
            ahead = self._ahead.pop(int(frame), None)
            if ahead is None:
                raise ValueError(
                    f"frame {frame} asked for before frame(s) {sorted(self._ahead)} that were pre-processed ahead"
                )
            return ahead
        result = preprocess_frame(
            frame,
            images,
            self.background,
            self.carver,
            self.cameras,
            self.library_scale,
            self.criteria,
            self.prior_xy,
            self.gate_m,
            self.protect,
            upright=self.upright,
            track=self.track,
            health_limits=self.health_limits,
        )
        if result.subject is not None:
            self.prior_xy = result.subject.ground_xy.copy()
            points = self.carver.grid.index_to_world(result.subject.voxels)
            grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
            self.protect = [
                cv2.dilate(reproject_voxels(points, self.carver.grid.voxel_size, cam), grow)
                for cam in self.background.cameras
            ]
        else:
            self.protect = None
        return result


def preprocess_frame(
    frame: int,
    images: list[np.ndarray],
    background: SequenceBackground,
    carver: VolumeCarver,
    cameras: list[PinholeCamera],
    library_scale: float,
    criteria: BlobCriteria | None = None,
    prior_xy: np.ndarray | None = None,
    gate_m: float = 0.5,
    protect: list[np.ndarray] | None = None,
    upright: bool = False,
    track: SubjectTrack | None = None,
    health_limits: HealthLimits | None = None,
) -> FrameFeatures:
    """§3.3 for one frame set: foreground, carving, blobs, subject selection, per-camera features.

    ``images`` full-resolution BGR frames, one per camera in ``cameras``
    order; ``library_scale`` px/m of the exemplar library.  ``track``: select the subject by it (and update it)
    instead of by ``prior_xy``; ``health_limits``: those of the frame's health record.
    """
    crit = criteria or BlobCriteria()
    t0 = time.perf_counter()
    seg = background.foreground(images, protect=protect)
    t1 = time.perf_counter()
    occ = carver.carve(seg)
    t2 = time.perf_counter()
    blobs = find_blobs(occ, carver.grid, crit)
    subject = track.select(blobs, carver.grid) if track is not None else select_subject(blobs, prior_xy, gate_m)
    health = frame_health(seg, occ, carver.grid.voxel_size, blobs, subject, health_limits, [c.name for c in cameras])
    t3 = time.perf_counter()
    feats: list[CameraFeatures | None] = [None] * len(cameras)
    if subject is not None and len(subject.upper):
        points = carver.grid.index_to_world(subject.upper)
        for c, cam in enumerate(cameras):
            if seg[c] is None:  # no signal from this camera in this frame
                continue
            feats[c] = camera_features(
                cam.name,
                images[c],
                seg[c],
                background.cameras[c],
                cam,
                points,
                carver.grid.voxel_size,
                library_scale,
                upright=upright,
            )
    t4 = time.perf_counter()
    timings = {"segmentation": t1 - t0, "carving": t2 - t1, "blobs": t3 - t2, "features": t4 - t3, "total": t4 - t0}
    return FrameFeatures(frame, feats, seg, occ, blobs, subject, timings, health)


__all__ = [
    "CameraFeatures",
    "FrameFeatures",
    "Preprocessor",
    "grid_read_mask",
    "preprocess_frame",
]
