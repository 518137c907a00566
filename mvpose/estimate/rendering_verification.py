"""Pose verification by rendering (§3.6.2, eq. 9): perspective silhouettes of candidate 3D poses against the images.

Each candidate (π, x) is rendered with perspective projection
(:func:`mvpose.render.rasterize.render_silhouette`, a :class:`BodyMesh` of
the generic model) into every camera that sees the subject, and compared
with that camera's foreground edges by the bi-directional chamfer distance

    O_c = ½ (mean over rendered edge pixels of the image DT
             + mean over the image edge pixels of their distance to the
               nearest rendered edge pixel)                              (px)

in the pixels of the camera the features are given in (the library scale for
:class:`mvpose.preprocess.foreground_features.CameraFeatures`).  The shape
likelihood is the product over cameras (eq. 9)

    log p_S(O | π, x) = Σ_c log p(O_c | π, x),

with p(O_c | π, x) ∝ exp(−O_c / σ) (σ = ``sigma_px``, default
:data:`DEFAULT_SIGMA_PX`) or a fitted PDF ``log_pdf(O) -> log p`` applied
elementwise (e.g. ``SelectionPdfs.log_pdf_positive``).  The texture term
p_T is a hook ``texture(poses, roots) -> (N,) log-likelihood``; without a
texture model (the first frames, §3.8) it is constant (0).  Candidates are
ranked by log p_S + log p_T; the paper uses no non-maximum suppression here
(u_PosVerRdr = 0) and keeps the best K_PosVerRdr.

The image edge pixels are those of the features (the subject's upper-body
silhouette above h_torso), all of them.  Counting only those within a margin
of each rendering's bounding box (6 px, the first implementation) leaves a
candidate unpunished for the part of the subject it does not cover: on the
real trial a torso lying along the spread arms then outscored the upright one.
Measured on ``configs/sim/no_plate.toml`` (tiny library, fast preset, full
system, eq. 7 error of the trajectory, with the colour cut of the unseen
pixels then on): box ± 6 px 33.8 / 11.9 cm on the "gestures" / "reach"
sequences, every edge pixel 20.0 / 10.9 cm, at the same time per frame.
``margin_px`` keeps the old measure.

Speed: each camera renders into a *render region* only, the features' box
(``roi``) grown by ``render_pad_px`` (a camera with a shifted principal point
and the region's size).  One kernel call per (camera, chunk of candidates)
renders each candidate's mask-only silhouette into one reused buffer and
scores it (:func:`~mvpose.estimate._rendering_kernels.render_and_match_poses`):
the rendered edge pixels read the image DT, and each image edge pixel finds
its nearest rendered edge pixel by a row search, never a full-image DT.
Where the region is cut from a larger image, a body crossing the cut gets
edge pixels along it (so a candidate leaving the region is penalised);
rendered edge pixels outside ``roi`` read the image DT at the nearest ``roi``
pixel plus their distance to it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mvpose.body.kinematics import as_pose_batch, forward_kinematics
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.estimate import _rendering_kernels as _k
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.edges import distance_transform, silhouette_edges
from mvpose.render.rasterize import DEFAULT_NEAR
from mvpose.thread_jobs import camera_chunks, run_jobs

#: σ (px) of p(O_c | π, x) ∝ exp(−O_c / σ) when no fitted PDF is given.  The ranking by shape alone does
#: not depend on σ (it is Σ_c O_c); σ only weighs shape against the texture term.  2 px is the typical
#: chamfer distance of a correct pose at the library scale (60 px/m), a placeholder until it is trained.
DEFAULT_SIGMA_PX = 2.0
#: Chamfer distance O_c (px) given to a candidate with no rendered edge pixel in a camera (out of view).
EMPTY_RENDER_PENALTY_PX = 20.0
#: A box margin (px) beyond any image: every image edge pixel counts for image → rendered.
ALL_EDGES_MARGIN = 1 << 30
#: Default mesh resolution (n_u latitude bands, n_v longitudes per part) of the verification renders, as
#: ``CascadeConfig.rdr_mesh_resolution``.
DEFAULT_MESH_RESOLUTION = (8, 12)


@dataclass(frozen=True, eq=False)
class EdgeFeatures:
    """Foreground edges of one camera in the pixels of ``camera`` (arrays cover ``roi`` only).

    edges : uint8 (h, w), nonzero on silhouette edge pixels; dt : float32 (h, w)
    distance (px) to the nearest edge pixel; roi : (x0, y0, x1, y1) half-open
    box of ``camera``'s image.  :class:`CameraFeatures` has the same fields.
    """

    camera: PinholeCamera
    edges: np.ndarray
    dt: np.ndarray
    roi: tuple[int, int, int, int]


def edge_features_from_mask(camera: PinholeCamera, mask) -> EdgeFeatures:
    """:class:`EdgeFeatures` of a full-image foreground ``mask`` (H, W) of ``camera`` (edges + exact DT)."""
    m = np.asarray(mask)
    if m.shape != (camera.height, camera.width):
        raise ValueError(
            f"mask of camera {camera.name!r} has shape {m.shape}, the camera's image is "
            f"{(camera.height, camera.width)} (rows, columns)"
        )
    edges = silhouette_edges(m)
    return EdgeFeatures(camera, edges, distance_transform(edges), (0, 0, camera.width, camera.height))


@dataclass(frozen=True, eq=False)
class RenderVerification:
    """Result of :func:`verify_by_rendering` for N input candidates over C cameras.

    order : (K,) indices of the kept candidates into the input, best first.
    pose, root, score : (K, 13) rad, (K, 3) m, (K,) log p_ST of the kept ones (eq. 9).
    shape_log_likelihood : (N,) log p_S = Σ_c camera_log_likelihood[:, c].
    texture_log_likelihood : (N,) log p_T (0 without a texture model).
    camera_log_likelihood : (N, C) log p(O_c | π, x) (0 for cameras without features).
    chamfer : (N, C) O_c in px of each camera's feature pixels (NaN without features).
    n_rendered_edges : (N, C) rendered edge pixels per candidate and camera.
    timings : seconds spent rendering + matching ("render_chamfer") and in total.
    """

    order: np.ndarray
    pose: np.ndarray
    root: np.ndarray
    score: np.ndarray
    shape_log_likelihood: np.ndarray
    texture_log_likelihood: np.ndarray
    camera_log_likelihood: np.ndarray
    chamfer: np.ndarray
    n_rendered_edges: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.order.shape[0])


@dataclass(frozen=True, eq=False)
class _CameraSetup:
    """Per-camera constants of one verification call."""

    region_camera: PinholeCamera
    origin: tuple[int, int]
    cuts: tuple[bool, bool, bool, bool]
    dt: np.ndarray
    roi_origin: tuple[int, int]
    image_edges: np.ndarray


def _region_camera(camera: PinholeCamera, region: tuple[int, int, int, int]) -> PinholeCamera:
    """``camera`` restricted to the pixel box ``region``: same pose, principal point shifted, region size."""
    x0, y0, x1, y1 = region
    K = np.array(camera.K, dtype=np.float64)
    K[0, 2] -= x0
    K[1, 2] -= y0
    return PinholeCamera(camera.name, (x1 - x0, y1 - y0), K, camera.dist, camera.R, camera.t)


def _camera_setup(c: int, camera, feature, render_pad_px: int) -> _CameraSetup:
    if not isinstance(camera, PinholeCamera):
        raise TypeError(f"cameras[{c}] must be a PinholeCamera, got {type(camera).__name__}")
    fcam = getattr(feature, "camera", None)
    if fcam is not None and tuple(fcam.size) != tuple(camera.size):
        raise ValueError(
            f"cameras[{c}] ({camera.name!r}) has image size {camera.size} but its features were made in a camera "
            f"of size {fcam.size}; pass the features' own camera (CameraFeatures.camera, scaled to the library "
            "scale) or cameras=None"
        )
    try:
        edges = np.asarray(feature.edges)
        dt = np.ascontiguousarray(feature.dt, dtype=np.float32)
        x0, y0, x1, y1 = (int(v) for v in feature.roi)
    except AttributeError as exc:
        raise TypeError(f"features_per_camera[{c}] needs edges, dt and roi (as CameraFeatures): {exc}") from None
    if edges.shape != (y1 - y0, x1 - x0) or dt.shape != edges.shape:
        raise ValueError(
            f"features_per_camera[{c}]: edges {edges.shape} and dt {dt.shape} must both cover roi "
            f"{(x0, y0, x1, y1)}, i.e. have shape {(y1 - y0, x1 - x0)}"
        )
    if not (0 <= x0 < x1 <= camera.width and 0 <= y0 < y1 <= camera.height):
        raise ValueError(f"features_per_camera[{c}]: roi {(x0, y0, x1, y1)} is not inside the image {camera.size}")
    rows, cols = np.nonzero(edges)
    image_edges = np.ascontiguousarray(np.stack([cols + x0, rows + y0], axis=1).astype(np.int32))
    pad = int(render_pad_px)
    region = (
        max(0, x0 - pad),
        max(0, y0 - pad),
        min(camera.width, x1 + pad),
        min(camera.height, y1 + pad),
    )
    cuts = (region[0] > 0, region[1] > 0, region[2] < camera.width, region[3] < camera.height)
    return _CameraSetup(_region_camera(camera, region), region[:2], cuts, dt, (x0, y0), image_edges)


def _verify_camera(
    c: int, s: _CameraSetup, mesh, transforms, margin: int, cap: float, chamfer, n_edges, start: int, stop: int
) -> None:
    """Render poses ``start`` … ``stop`` - 1 into camera ``c``'s region; fill those rows of column ``c`` of
    ``chamfer`` / ``n_edges``.  One kernel call: the render (as :func:`render_silhouette` with
    ``mask_only``) and the chamfer of every pose of the chunk."""
    cam = s.region_camera
    w, h = cam.size
    K = cam.K
    col_chamfer = np.empty(int(stop) - int(start))
    col_edges = np.empty(int(stop) - int(start), dtype=np.int64)
    _k.render_and_match_poses(
        mesh.vertices, mesh.vertex_part, mesh.triangles, mesh.triangle_part, *mesh.polygon_fill_args,
        transforms[int(start) : int(stop)],
        np.ascontiguousarray(cam.R, dtype=np.float64), np.ascontiguousarray(cam.t, dtype=np.float64),
        float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]),
        np.ascontiguousarray(cam.dist, dtype=np.float64), DEFAULT_NEAR, np.empty((h, w), dtype=np.uint8),
        *s.origin, *s.cuts, s.dt, *s.roi_origin, s.image_edges, int(margin), EMPTY_RENDER_PENALTY_PX, float(cap),
        col_chamfer, col_edges,
    )  # fmt: skip
    chamfer[start:stop, c] = col_chamfer
    n_edges[start:stop, c] = col_edges


def _log_likelihood(chamfer: np.ndarray, have: np.ndarray, sigma_px: float, log_pdf) -> np.ndarray:
    out = np.zeros_like(chamfer)
    if log_pdf is None:
        out[:, have] = -chamfer[:, have] / sigma_px
    else:
        vals = np.asarray(log_pdf(chamfer[:, have]), dtype=np.float64)
        if vals.shape != chamfer[:, have].shape:
            raise ValueError(f"log_pdf must return one value per observation, shape {chamfer[:, have].shape}")
        out[:, have] = vals
    return out


def verify_by_rendering(
    model,
    poses,
    roots,
    cameras,
    features_per_camera,
    *,
    k_keep: int,
    texture: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    log_pdf: Callable[[np.ndarray], np.ndarray] | None = None,
    sigma_px: float = DEFAULT_SIGMA_PX,
    mesh: BodyMesh | None = None,
    mesh_resolution: tuple[int, int] = DEFAULT_MESH_RESOLUTION,
    margin_px: int | None = None,
    truncate_px: float | None = None,
    render_pad_px: int = 12,
    n_threads: int = 1,
) -> RenderVerification:
    """Rank candidate 3D poses by the rendering likelihood of eq. 9 and keep the best ``k_keep`` (K_PosVerRdr).

    ``model`` : BodyModel; ``poses`` (N, 13) world joint angles (rad); ``roots`` (N, 3) torso centres (world m).
    ``cameras`` : per camera the PinholeCamera whose pixels the features are in (for CameraFeatures its
    ``camera``, scaled to the library scale); None takes ``features_per_camera[c].camera``.
    ``features_per_camera`` : per camera CameraFeatures / :class:`EdgeFeatures` (edges, dt, roi) or None for a
    camera that does not see the subject (it adds nothing to eq. 9).
    ``texture`` : hook ``texture(poses, roots) -> (N,)`` log p_T; None: constant (§3.8 not yet available).
    ``log_pdf`` : fitted log p(O_c | π, x) applied elementwise to the (N, C') chamfer values; None:
    −O_c / ``sigma_px``.  ``mesh`` : a prebuilt BodyMesh (else one of ``mesh_resolution`` (n_u, n_v)).
    ``margin_px`` : None (default): every image edge pixel of the features counts for image → rendered;
    an int: only those within this many px of the rendering's bounding box.
    ``truncate_px`` : None (default, the paper): the plain chamfer; a distance (px): each pixel's distance is
    capped there in both directions (a robust chamfer, module docstring).
    ``render_pad_px`` : px by which each camera's render region exceeds the features' roi.
    ``n_threads`` : threads over cameras (the render and chamfer kernels release the GIL); results are
    identical for any value.
    """
    t_start = time.perf_counter()
    p, r = as_pose_batch(poses, roots)
    n = p.shape[0]
    feats = list(features_per_camera)
    cams = [getattr(f, "camera", None) for f in feats] if cameras is None else list(cameras)
    if len(cams) != len(feats):
        raise ValueError(f"got {len(cams)} cameras but {len(feats)} entries of features_per_camera (one per camera)")
    if int(k_keep) < 1:
        raise ValueError(f"k_keep (K_PosVerRdr) must be >= 1, got {k_keep}")
    if not sigma_px > 0:
        raise ValueError(f"sigma_px must be > 0 px, got {sigma_px}")
    if (margin_px is not None and int(margin_px) < 0) or int(render_pad_px) < 0:
        raise ValueError(f"margin_px and render_pad_px must be >= 0, got {margin_px}, {render_pad_px}")
    margin = ALL_EDGES_MARGIN if margin_px is None else int(margin_px)
    if truncate_px is not None and not truncate_px > 0:
        raise ValueError(f"truncate_px must be None (no truncation) or > 0 px, got {truncate_px}")
    cap = np.inf if truncate_px is None else float(truncate_px)
    if mesh is None:
        mesh = BodyMesh.from_model(model, *mesh_resolution)
    elif not isinstance(mesh, BodyMesh):
        raise TypeError(f"mesh must be a BodyMesh, got {type(mesh).__name__}")
    n_cam = len(feats)
    setups = [None if f is None else _camera_setup(c, cams[c], f, render_pad_px) for c, f in enumerate(feats)]
    have = np.array([s is not None for s in setups], dtype=bool)

    chamfer = np.full((n, n_cam), np.nan)
    n_edges = np.zeros((n, n_cam), dtype=np.int64)
    t_render = time.perf_counter()
    if n > 0 and have.any():
        transforms = np.ascontiguousarray(forward_kinematics(model, p, r).part_transforms, dtype=np.float64)
        if transforms.shape[1] != mesh.n_parts:
            raise ValueError(
                f"the mesh has {mesh.n_parts} parts but the body model {transforms.shape[1]}: build the mesh "
                "from the same model (BodyMesh.from_model)"
            )

        def job(c: int, start: int, stop: int) -> None:
            _verify_camera(c, setups[c], mesh, transforms, margin, cap, chamfer, n_edges, start, stop)

        # (camera, chunk of poses) jobs: 3 cameras keep 2 threads busy to the end.
        run_jobs(job, camera_chunks([n if s is not None else 0 for s in setups], n_threads), n_threads)
    t_render = time.perf_counter() - t_render

    cam_ll = _log_likelihood(chamfer, have, float(sigma_px), log_pdf)
    shape_ll = cam_ll.sum(axis=1)
    if texture is None:
        tex_ll = np.zeros(n)
    else:
        tex_ll = np.asarray(texture(p, r), dtype=np.float64)
        if tex_ll.shape != (n,):
            raise ValueError(f"texture(poses, roots) must return ({n},) log-likelihoods, got shape {tex_ll.shape}")
    total = shape_ll + tex_ll
    order = np.argsort(-total, kind="stable")[: int(k_keep)]
    return RenderVerification(
        order=order,
        pose=p[order],
        root=r[order],
        score=total[order],
        shape_log_likelihood=shape_ll,
        texture_log_likelihood=tex_ll,
        camera_log_likelihood=cam_ll,
        chamfer=chamfer,
        n_rendered_edges=n_edges,
        timings={"render_chamfer": t_render, "total": time.perf_counter() - t_start},
    )
