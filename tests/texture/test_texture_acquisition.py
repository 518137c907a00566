"""Texture acquisition (§3.8): normalised RGB, scene luminance, projection, occlusion and camera fusion.

The synthetic scenes paint each body part a flat colour into the pixels the project renderer labels with it
(the helpers here are shared by the model and figure tests).  Visibility is checked against a brute-force
reference: a dense march (1 mm) along the segment camera -> texel through every other part's bounding sphere,
evaluating the inside-outside function of eq. 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import forward_kinematics
from mvpose.body.superquadric import inside_outside
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import MvposeError
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.rasterize import render_silhouette
from mvpose.texture.texture_acquisition import (
    DEFAULT_MIN_COS,
    acquire_textures,
    normalised_rgb,
    scene_luminance,
    stack_cameras,
)
from mvpose.texture.texture_layout import TextureLayout

ROOT = np.array([0.2, -0.1, 1.25])
#: Arms hanging slightly away from the body.
POSE_DOWN_DEG = [90, 90, 0, 0, 0, 0, 15, 0, 15, 0, 15, 0, 15]
#: Left arm across the chest (in front of the torso seen from the front), right arm down.
POSE_CROSS_DEG = [90, 90, 0, 0, 0, 130, 80, 0, 20, 0, 15, 0, 10]
#: Left arm raised forward and bent, right arm down: asymmetric, for the likelihood tests.
POSE_ASYM_DEG = [90, 90, 20, 0, 0, 60, 70, 0, 60, 10, 20, 0, 20]
#: Flat BGR colour of each part: torso red, neck skin, head yellow, left arm blue, right arm green, hands skin.
PALETTE_BGR = np.array(
    [
        [40, 40, 210],
        [150, 180, 230],
        [20, 200, 230],
        [210, 70, 40],
        [230, 110, 60],
        [150, 180, 230],
        [40, 190, 40],
        [90, 220, 120],
        [150, 180, 230],
    ],
    dtype=np.uint8,
)
BACKGROUND_BGR = (128, 128, 128)


def look_at_camera(centre, target, *, f=700.0, size=(640, 480), dist=None, name="cam") -> PinholeCamera:
    """A PinholeCamera at ``centre`` (world m) looking at ``target``, OpenCV axes."""
    z = np.asarray(target, float) - np.asarray(centre, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.vstack([x, y, z])
    w, h = size
    K = np.array([[f, 0.0, 0.5 * w - 2.5], [0.0, f, 0.5 * h + 1.5], [0.0, 0.0, 1.0]])
    return PinholeCamera(name, size, K, np.zeros(5) if dist is None else dist, R, -R @ np.asarray(centre, float))


def ring_cameras(azimuths_deg, *, root=ROOT, radius=3.5, height=1.9, **kw) -> list[PinholeCamera]:
    """Cameras on a circle about ``root`` at the given azimuths (deg; 0 = in front of a body with ψt = 0)."""
    cams = []
    for i, az in enumerate(np.radians(azimuths_deg)):
        centre = np.array([root[0] + radius * math.cos(az), root[1] + radius * math.sin(az), height])
        cams.append(look_at_camera(centre, root, name=f"cam_{i}", **kw))
    return cams


def paint_images(model, mesh, pose_deg, root, cameras) -> list[np.ndarray]:
    """BGR images of the body with every part painted its PALETTE_BGR colour (renderer part labels)."""
    T = forward_kinematics(model, np.radians(pose_deg), root).part_transforms[0]
    images = []
    for cam in cameras:
        r = render_silhouette(mesh, T, cam)
        img = np.empty((cam.height, cam.width, 3), dtype=np.uint8)
        img[:] = BACKGROUND_BGR
        inside = r.labels >= 0
        img[inside] = PALETTE_BGR[r.labels[inside]]
        images.append(img)
    return images


def brute_force_visibility(layout, model, pose_deg, root, cameras, *, min_cos=DEFAULT_MIN_COS, step_m=1e-3):
    """Per camera and texel: (visible (C, T) bool, cos (C, T), min F over other parts on the segment (C, T)).

    Visible: faces the camera (cos > min_cos), in front of it (depth > 5 cm), projects into [0, w-1] x [0, h-1]
    and no other part contains a point of the 1 mm march along the segment from the camera centre.
    """
    from mvpose.body.superquadric import bounding_radius

    T = forward_kinematics(model, np.radians(pose_deg), root).part_transforms[0]
    part = layout.part
    X = np.einsum("tij,tj->ti", T[part, :3, :3], layout.points) + T[part, :3, 3]
    N = np.einsum("tij,tj->ti", T[part, :3, :3], layout.normals)
    n_cam, n_tex = len(cameras), layout.n_texels
    visible = np.zeros((n_cam, n_tex), dtype=bool)
    cos = np.zeros((n_cam, n_tex))
    min_f = np.full((n_cam, n_tex), np.inf)
    for c, cam in enumerate(cameras):
        v = cam.centre - X
        cos[c] = np.sum(v * N, axis=1) / np.linalg.norm(v, axis=1)
        px = cam.project(X)
        inside = (px[:, 0] >= 0) & (px[:, 0] <= cam.width - 1) & (px[:, 1] >= 0) & (px[:, 1] <= cam.height - 1)
        cand = (cos[c] > min_cos) & (cam.depth(X) > 0.05) & inside
        d = X - cam.centre
        for q in range(model.n_parts):
            r = bounding_radius(model.sq_params[q])
            w = T[q, :3, 3] - cam.centre
            a = np.sum(d * d, axis=1)
            b = -2.0 * d @ w
            cc = w @ w - r * r
            disc = b * b - 4 * a * cc
            todo = np.nonzero(cand & (part != q) & (disc >= 0))[0]
            for t in todo:
                s = math.sqrt(disc[t])
                lo, hi = max(0.0, (-b[t] - s) / (2 * a[t])), min(1.0, (-b[t] + s) / (2 * a[t]))
                if lo > hi:
                    continue
                n = max(2, math.ceil((hi - lo) * math.sqrt(a[t]) / step_m) + 1)
                lam = np.linspace(lo, hi, n)
                pts = cam.centre + lam[:, None] * d[t]
                local = (pts - T[q, :3, 3]) @ T[q, :3, :3]
                min_f[c, t] = min(min_f[c, t], float(inside_outside(model.sq_params[q], local).min()))
        visible[c] = cand & ~(min_f[c] < 1.0)
    return visible, cos, min_f


@pytest.fixture(scope="module")
def model():
    return load_body_model()


@pytest.fixture(scope="module")
def layout(model):
    return TextureLayout.from_model(model)


@pytest.fixture(scope="module")
def mesh(model):
    return BodyMesh.from_model(model, 32, 48)


# -- colours ---------------------------------------------------------------------------------------------


def test_scene_luminance_is_the_mean_of_r_plus_g_plus_b():
    img = np.array([[[10, 20, 30], [0, 0, 255]], [[1, 2, 3], [100, 100, 100]], [[7, 8, 9], [0, 0, 0]]], np.uint8)
    sums = [60, 255, 6, 300, 24, 0]
    assert scene_luminance(img, stride=1) == pytest.approx(np.mean(sums))
    # stride 2 keeps rows 0, 2 and column 0
    assert scene_luminance(img, stride=2) == pytest.approx(np.mean([60, 24]))
    mask = np.array([[1, 0], [0, 1], [0, 0]])
    assert scene_luminance(img, mask=mask) == pytest.approx(np.mean([60, 300]))
    with pytest.raises(MvposeError, match="selects no pixel"):
        scene_luminance(img, mask=np.zeros((3, 2)))
    with pytest.raises(MvposeError, match="BGR uint8"):
        scene_luminance(img.astype(np.float32))


def test_normalised_rgb_divides_each_channel_by_the_luminance_in_rgb_order():
    img = np.zeros((2, 2, 3), np.uint8)
    img[0, 0] = (10, 20, 30)  # B, G, R
    img[1, 1] = (200, 100, 50)
    lum = (60 + 350) / 4.0
    rgb = normalised_rgb(img)
    np.testing.assert_allclose(rgb[0, 0], [30 / lum, 20 / lum, 10 / lum])
    np.testing.assert_allclose(rgb[1, 1], [50 / lum, 100 / lum, 200 / lum])
    np.testing.assert_allclose(normalised_rgb(img, luminance=2.0)[1, 1], [25.0, 50.0, 100.0])
    # a uniformly brighter or darker image gives the same normalised colours (the point of §3.8's space)
    np.testing.assert_allclose(normalised_rgb(img // 2 * 2), normalised_rgb((img // 2 * 2) // 2), atol=1e-12)


# -- geometry --------------------------------------------------------------------------------------------


def test_texels_land_where_the_camera_projects_them_with_distortion(model, layout):
    # Image whose R channel is the column and G channel the row: bilinear sampling returns the coordinates.
    cam = look_at_camera([3.6, -1.0, 1.6], ROOT, f=220.0, size=(250, 250), dist=np.array([-0.2, 0.05, 1e-3, -1e-3, 0]))
    jj, ii = np.meshgrid(np.arange(250), np.arange(250))
    img = np.stack([np.full_like(ii, 7), ii, jj], axis=2).astype(np.uint8)
    acq = acquire_textures(layout, model, [img], [cam], np.radians(POSE_DOWN_DEG), ROOT, luminance=[1.0])
    ok = acq.valid[0]
    assert ok.sum() > 500
    T = forward_kinematics(model, np.radians(POSE_DOWN_DEG), ROOT).part_transforms[0]
    X = np.einsum("tij,tj->ti", T[layout.part, :3, :3], layout.points) + T[layout.part, :3, 3]
    px = cam.project(X[ok])
    np.testing.assert_allclose(acq.colours[0, ok, 0], px[:, 0], atol=1e-6)  # r = column
    np.testing.assert_allclose(acq.colours[0, ok, 1], px[:, 1], atol=1e-6)  # g = row
    np.testing.assert_allclose(acq.colours[0, ok, 2], 7.0)
    assert np.isnan(acq.colours[0, ~ok]).all()


def test_painted_colours_are_recovered(model, layout, mesh):
    cams = ring_cameras([0, 120, 240])
    images = paint_images(model, mesh, POSE_DOWN_DEG, ROOT, cams)
    acq = acquire_textures(layout, model, images, cams, np.radians(POSE_DOWN_DEG), ROOT)
    # the default luminance is the mean over every 4th row and column
    for c, img in enumerate(images):
        assert acq.luminance[c] == pytest.approx(img[::4, ::4].astype(np.int64).sum(axis=2).mean())
    ok = acq.valid[0]
    lum = acq.luminance[acq.camera[0, ok]]
    expected = PALETTE_BGR[layout.part[ok]][:, ::-1] / lum[:, None]
    exact = np.all(np.abs(acq.colours[0, ok] - expected) < 1e-9, axis=1)
    for b, name in enumerate(layout.part_names):
        sel = layout.part[ok] == b
        assert sel.sum() >= 0.3 * (layout.part == b).sum(), name  # most of every part is seen
        # The rest lie within a pixel of an outline or of the next part's colour (bilinear mixes): small
        # parts (hands are ~7 px wide here) have relatively more of them.
        assert exact[sel].mean() > 0.7, name
    assert exact.mean() > 0.93


def test_occluded_texels_are_not_sampled(model, layout, mesh):
    cam = ring_cameras([0])  # in front: the left arm crosses the chest
    images = paint_images(model, mesh, POSE_CROSS_DEG, ROOT, cam)
    pose = np.radians(POSE_CROSS_DEG)
    acq = acquire_textures(layout, model, images, cam, pose, ROOT)
    raw = acquire_textures(layout, model, images, cam, pose, ROOT, occlusion=False)
    visible, _, min_f = brute_force_visibility(layout, model, POSE_CROSS_DEG, ROOT, cam)
    torso = layout.part == 0
    hidden = torso & raw.valid[0] & ~visible[0]
    assert hidden.sum() > 30  # the arm hides a real patch of the chest
    assert not acq.valid[0, hidden].any()

    # Without the ray test those texels take the colour of the part in front (the left arm's blues where it
    # crosses the chest, the neck's and arms' own colours where the torso is inside them); with it no torso
    # texel shows the arm.
    def painted(colours, parts):
        ref = PALETTE_BGR[parts][:, ::-1] / acq.luminance[0]
        return np.any(np.all(np.abs(colours[:, None, :] - ref[None]) < 1e-9, axis=2), axis=1)

    red_raw = painted(raw.colours[0], [0])
    assert red_raw[hidden].mean() < 0.1
    arm_raw = painted(raw.colours[0], [3, 4, 5])
    assert arm_raw[hidden].sum() > 20
    arm_seen = painted(acq.colours[0], [3, 4, 5]) & torso & acq.valid[0]
    assert arm_seen.sum() <= 2  # at most a texel on the arm's outline
    # The kernel's exact ray test agrees with the brute-force march except for rays grazing a part.
    disagree = acq.valid[0] != visible[0]
    assert disagree.mean() < 0.005
    assert np.all(np.abs(min_f[0, disagree] - 1.0) < 0.02)


def test_ray_test_agrees_with_brute_force_on_random_poses(model, layout):
    rng = np.random.default_rng(5)
    cams = ring_cameras([15, 150, 260])
    blank = [np.full((c.height, c.width, 3), 100, np.uint8) for c in cams]
    n_dis = n_all = 0
    for _ in range(2):
        pose_deg = np.array(POSE_DOWN_DEG, float) + rng.uniform(-1, 1, 13) * [8, 8, 60, 20, 30, *[60] * 8]
        pose_deg[[6, 10]] = rng.uniform(10, 120, 2)
        pose_deg[[8, 12]] = rng.uniform(0, 120, 2)
        visible, _, min_f = brute_force_visibility(layout, model, pose_deg, ROOT, cams)
        for c, cam in enumerate(cams):
            acq = acquire_textures(layout, model, [blank[c]], [cam], np.radians(pose_deg), ROOT)
            disagree = acq.valid[0] != visible[c]
            n_dis += disagree.sum()
            n_all += disagree.size
            assert np.all(np.abs(min_f[c, disagree] - 1.0) < 0.02)
    assert n_dis / n_all < 0.003


def test_fused_camera_has_the_smallest_normal_ray_angle(model, layout, mesh):
    cams = ring_cameras([0, 100, 200, 290])
    images = paint_images(model, mesh, POSE_ASYM_DEG, ROOT, cams)
    acq = acquire_textures(layout, model, images, cams, np.radians(POSE_ASYM_DEG), ROOT)
    visible, cos, min_f = brute_force_visibility(layout, model, POSE_ASYM_DEG, ROOT, cams)
    masked = np.where(visible, cos, -np.inf)
    expected = np.where(visible.any(axis=0), np.argmax(masked, axis=0), -1)
    grazing = np.any(np.abs(min_f - 1.0) < 0.02, axis=0)
    agree = acq.camera[0] == expected
    assert np.all(agree | grazing)
    assert agree.mean() > 0.99
    ok = acq.valid[0]
    np.testing.assert_allclose(acq.cos[0, ok], cos[acq.camera[0, ok], np.nonzero(ok)[0]])
    # several cameras contribute (the fused map stitches them)
    assert len(np.unique(acq.camera[0, ok])) == 4


def test_visibility_agrees_with_the_renderer_z_buffer(model, layout, mesh):
    cams = ring_cameras([0, 120, 240])
    T = forward_kinematics(model, np.radians(POSE_CROSS_DEG), ROOT).part_transforms[0]
    X = np.einsum("tij,tj->ti", T[layout.part, :3, :3], layout.points) + T[layout.part, :3, 3]
    agree = []
    for cam in cams:
        blank = np.full((cam.height, cam.width, 3), 90, np.uint8)
        acq = acquire_textures(layout, model, [blank], [cam], np.radians(POSE_CROSS_DEG), ROOT)
        ren = render_silhouette(mesh, T, cam)
        px = np.rint(cam.project(X)).astype(int)
        inside = (px[:, 0] >= 0) & (px[:, 0] < cam.width) & (px[:, 1] >= 0) & (px[:, 1] < cam.height)
        ok = acq.valid[0] & inside
        label = ren.labels[px[ok, 1], px[ok, 0]]
        agree.append(np.mean(label == layout.part[ok]))
    # the texel's pixel shows its own part in the z-buffer (misses only at outlines of the tessellated mesh)
    assert min(agree) > 0.97


# -- inputs ----------------------------------------------------------------------------------------------


def test_unusable_cameras_and_bad_inputs(model, layout, mesh):
    cams = ring_cameras([0, 180])
    images = paint_images(model, mesh, POSE_DOWN_DEG, ROOT, cams)
    pose = np.radians(POSE_DOWN_DEG)
    only_front = acquire_textures(layout, model, [images[0], None], cams, pose, ROOT)
    assert set(np.unique(only_front.camera[0])) <= {-1, 0}
    black = acquire_textures(layout, model, [images[0], np.zeros_like(images[1])], cams, pose, ROOT)
    assert set(np.unique(black.camera[0])) <= {-1, 0}
    assert np.isnan(black.luminance[1])
    with pytest.raises(MvposeError, match="one image"):
        acquire_textures(layout, model, images[:1], cams, pose, ROOT)
    with pytest.raises(MvposeError, match="full-resolution"):
        acquire_textures(layout, model, [images[0][::2, ::2], images[1]], cams, pose, ROOT)
    with pytest.raises(MvposeError, match="PinholeCamera"):
        stack_cameras(images, [cams[0], "cam"])
    other = load_body_model()
    from mvpose.texture.texture_layout import TextureLayout as Layout

    small = Layout.from_model(other, {"torso": 4})
    acq = acquire_textures(small, other, images, cams, pose, ROOT)
    assert acq.colours.shape == (1, small.n_texels, 3)
    # a read-only frame is accepted (copied)
    ro = images[0].copy()
    ro.setflags(write=False)
    acq_ro = acquire_textures(layout, model, [ro, images[1]], cams, pose, ROOT)
    np.testing.assert_array_equal(acq_ro.camera, acquire_textures(layout, model, images, cams, pose, ROOT).camera)


def test_ray_test_answers_are_unchanged_by_the_superset_cones(model):
    """segment_hits_part with the cones of the occlusion bounds answers as with those columns zeroed (no cones)."""
    from mvpose.render import _rim_kernels as rk
    from mvpose.texture import _texture_kernels as tk
    from mvpose.texture.texture_layout import occlusion_bounds

    rng = np.random.default_rng(11)
    sq = np.ascontiguousarray(model.sq_params)
    bounds = np.ascontiguousarray(np.stack([occlusion_bounds(r) for r in sq]))
    off = bounds.copy()
    off[:, 9:] = 0.0
    poses = np.radians(np.array(POSE_DOWN_DEG, float) + rng.uniform(-1, 1, (4, 13)) * [8, 8, 60, 20, 30, *[60] * 8])
    T = np.ascontiguousarray(forward_kinematics(model, poses, np.tile(ROOT, (4, 1))).part_transforms)
    hits = certified = 0
    for n in range(4):
        for q in range(model.n_parts):
            centre = T[n, q, :3, 3]
            for _ in range(300):
                # segments from a far camera to points around the part, many grazing it
                cam = centre + rng.normal(size=3) * 3.0
                p = centre + rng.normal(size=3) * 1.3 * bounds[q, 2]
                want = tk.segment_hits_part(*cam, *p, T, n, q, sq, off)
                assert tk.segment_hits_part(*cam, *p, T, n, q, sq, bounds) == want
                hits += want
                if not want:
                    R, t = T[n, q, :3, :3], T[n, q, :3, 3]
                    c, d = R.T @ (cam - t), R.T @ (p - cam)
                    certified += rk.misses_cones(bounds, 9, q, *c, *d, 0.0, 1.0)
    assert hits > 500 and certified > 500
