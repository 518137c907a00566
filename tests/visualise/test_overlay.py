"""Drawing the model over camera images: projection, skeleton pixels, silhouettes, tiling."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvpose.body.kinematics import forward_kinematics
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.rasterize import render_silhouette
from mvpose.simulate.camera_rig import look_at_rotation
from mvpose.visualise import RenderError
from mvpose.visualise.overlay import (
    SIDE_COLOURS,
    SKELETON_SIDES,
    OverlayDrawer,
    compose,
    draw_skeleton,
    project_to_tile,
    resize_to_tile,
    skeleton_points,
    tile_layout,
)
from tests.visualise.conftest import POSE_DEG, ROOT, frame_image


def _pose():
    return np.radians(POSE_DEG)[None], ROOT[None]


def _reference_skeleton(kp: np.ndarray) -> np.ndarray:
    """Head, Neck (shoulder midpoint), L shoulder/elbow/wrist, R shoulder/elbow/wrist, torso: written out."""
    torso, head, ls, le, lw, rs, re, rw = kp
    return np.array([head, (ls + rs) / 2, ls, le, lw, rs, re, rw, torso])


def _cv2_project(camera, points: np.ndarray) -> np.ndarray:
    uv, _ = cv2.projectPoints(points.reshape(-1, 1, 3), camera.rvec, camera.t, camera.K, camera.dist)
    return uv.reshape(-1, 2)


def test_skeleton_points_order_and_neck(model):
    kp = forward_kinematics(model, *_pose()).keypoints
    np.testing.assert_allclose(skeleton_points(kp)[0], _reference_skeleton(kp[0]))
    assert skeleton_points(kp).shape == (1, 9, 3)
    with pytest.raises(ValueError, match=r"\(\.\.\., 8, 3\)"):
        skeleton_points(np.zeros((9, 3)))


@pytest.mark.parametrize("scale", [1.0, 0.5, 1.7])
def test_project_to_tile_matches_cv2(cameras, model, scale):
    sk = _reference_skeleton(forward_kinematics(model, *_pose()).keypoints[0])
    for camera in cameras:
        uv, vis = project_to_tile(camera, sk, scale)
        assert vis.all()
        np.testing.assert_allclose(uv, scale * (_cv2_project(camera, sk) + 0.5) - 0.5, atol=1e-6)


def test_project_to_tile_hides_points_behind_and_nan(cameras):
    camera = cameras[0]
    behind = camera.centre - 2.0 * camera.R[2]  # 2 m behind the camera
    uv, vis = project_to_tile(camera, np.array([behind, [np.nan] * 3, ROOT]))
    assert vis.tolist() == [False, False, True]
    assert np.isnan(uv[:2]).all()


def _check_dots(canvas, layout, cameras, sk, radius, scales):
    """Each dot's centre pixel (at cv2.projectPoints) has its side's colour, unless a later dot covers it."""
    checked = 0
    for c, camera in enumerate(cameras):
        uv = scales[c] * (_cv2_project(camera, sk) + 0.5) - 0.5
        x0, y0 = layout.origins[c]
        w, h = layout.tile_sizes[c]
        for i, side in enumerate(SKELETON_SIDES):
            later = uv[i + 1 :]
            if len(later) and np.linalg.norm(later - uv[i], axis=1).min() <= radius + 2:
                continue
            col, row = np.round(uv[i]).astype(int)
            if not (0 <= col < w and 0 <= row < h):
                continue
            np.testing.assert_array_equal(canvas[y0 + row, x0 + col], SIDE_COLOURS[side], err_msg=f"{camera.name} {i}")
            checked += 1
    return checked


def test_skeleton_pixels_at_projected_keypoints_full_resolution(cameras, model):
    """Tiles at the images' own size (the portrait one enlarged to the common height)."""
    pose, root = _pose()
    kp = forward_kinematics(model, pose, root).keypoints
    drawer = OverlayDrawer(cameras, model, height=120)
    images = [frame_image(c.size, 0) for c in cameras]
    canvas = drawer.draw(images, kp, pose, root, [("frame 0", (255, 255, 255))])
    assert canvas.shape == (drawer.size[1], drawer.size[0], 3)
    assert drawer.layout.scales[:2] == (1.0, 1.0)
    checked = _check_dots(
        canvas, drawer.layout, cameras, _reference_skeleton(kp[0]), drawer.radius, drawer.layout.scales
    )
    assert checked >= 12


def test_skeleton_pixels_at_reduced_resolution(cameras, model):
    """Large images drawn into small tiles: the dots sit at s (u + 0.5) - 0.5 of the full-resolution projection."""
    big = [c.scaled(4.0) for c in cameras]
    pose, root = _pose()
    kp = forward_kinematics(model, pose, root).keypoints
    drawer = OverlayDrawer(big, model, height=150)
    canvas = drawer.draw([frame_image(c.size, 0) for c in big], kp, pose, root)
    assert drawer.layout.scales[0] == pytest.approx(150 / 480)
    assert (
        _check_dots(canvas, drawer.layout, big, _reference_skeleton(kp[0]), drawer.radius, drawer.layout.scales) >= 12
    )


def test_silhouette_is_drawn_where_the_model_renders(cameras, model):
    pose, root = _pose()
    drawer = OverlayDrawer(cameras, model, height=120)
    images = [frame_image(c.size, 0) for c in cameras]
    canvas = drawer.draw(images, None, pose, root)  # silhouette only, no skeleton
    mesh = BodyMesh.from_model(model)
    T = forward_kinematics(model, pose, root).part_transforms[0]
    for c, camera in enumerate(drawer.tile_cameras):
        mask = render_silhouette(mesh, T, camera).mask > 0
        assert mask.sum() > 50
        x0, y0 = drawer.layout.origins[c]
        w, h = drawer.layout.tile_sizes[c]
        tile = canvas[y0 : y0 + h, x0 : x0 + w].astype(int)
        changed = np.abs(tile - resize_to_tile(images[c], (w, h)).astype(int)).sum(axis=2) > 0
        far = cv2.dilate(mask.astype(np.uint8), np.ones((9, 9), np.uint8)) == 0
        far[:20] = False  # the camera label
        assert changed[mask].mean() > 0.95  # the fill tints every silhouette pixel
        assert not changed[far].any()  # nothing drawn away from the body


def test_no_estimate_draws_only_images_and_labels(cameras, model):
    drawer = OverlayDrawer(cameras, model, height=120)
    images = [frame_image(c.size, 3) for c in cameras]
    canvas = drawer.draw(images)
    x0, y0 = drawer.layout.origins[0]
    tile = canvas[y0 : y0 + 120, x0 : x0 + 160]
    np.testing.assert_array_equal(tile[30:], images[0][30:])


def test_draw_rejects_images_of_other_cameras(cameras, model):
    drawer = OverlayDrawer(cameras, model, height=120)
    with pytest.raises(RenderError, match="cam_a: image is 10x10"):
        drawer.draw([np.zeros((10, 10, 3), np.uint8)] * 3)
    with pytest.raises(RenderError, match="2 images for 3 cameras"):
        drawer.draw([frame_image(c.size, 0) for c in cameras[:2]])


def test_skeleton_far_outside_the_tile_is_clipped():
    tile = np.zeros((50, 60, 3), np.uint8)
    px = np.tile([30.0, 25.0], (9, 1))
    px[4] = [1e9, 25.0]  # the left wrist far off to the right: its bone crosses the tile
    px[7] = [-4e8, -3e8]
    draw_skeleton(tile, px, np.ones(9, bool))
    row = tile[25, 35:]
    assert (row == SIDE_COLOURS["l"]).all(axis=1).sum() > 10


def test_layout_four_portrait_views():
    layout = tile_layout([(1088, 1920)] * 4, 540)
    assert layout.tile_sizes == ((306, 540),) * 4
    assert [x for x, _ in layout.origins] == [0, 306, 612, 918]
    assert {y for _, y in layout.origins} == {layout.header}
    assert layout.size == (1224, layout.header + 540)
    assert layout.size[1] % 2 == 0


def test_layout_wraps_wide_rows_and_keeps_even_sizes():
    one_row = tile_layout([(1920, 1080)] * 4, 540)
    assert one_row.size[0] == 3840 and len({y for _, y in one_row.origins}) == 1
    five = tile_layout([(1920, 1080)] * 5, 540)
    rows = [y for _, y in five.origins]
    assert rows == [rows[0]] * 3 + [rows[0] + 540] * 2
    assert five.size == (2880, five.header + 1080)
    assert five.origins[3][0] == 480  # the short row is centred
    mixed = tile_layout([(641, 480), (1088, 1920), (333, 333)], 101)
    assert all(s % 2 == 0 for s in mixed.size)
    assert [h for _, h in mixed.tile_sizes] == [101] * 3
    assert mixed.size[0] >= sum(w for w, _ in mixed.tile_sizes)


def test_layout_rejects_bad_heights():
    with pytest.raises(RenderError, match=">= 16"):
        tile_layout([(640, 480)], 8)
    with pytest.raises(RenderError, match="at least one camera"):
        tile_layout([], 100)


def test_compose_places_tiles_and_header():
    layout = tile_layout([(40, 30), (20, 30)], 30, header=16)
    tiles = [np.full((30, 40, 3), 100, np.uint8), np.full((30, 20, 3), 200, np.uint8)]
    frame = compose(tiles, layout, [("frame 1", (255, 255, 255))])
    assert frame.shape == (46, 60, 3)
    assert (frame[16:, :40] == 100).all() and (frame[16:, 40:] == 200).all()
    assert frame[:16].max() == 255
    with pytest.raises(ValueError, match="2 tiles"):
        compose(tiles[:1], layout)


def test_four_portrait_cameras_draw_a_reasonable_frame(model):
    """The real trial's case: 4 portrait 1088x1920 views give a 1224 px wide frame at 540 px."""
    cams = []
    for k in range(4):
        a = np.pi / 2 * k + 0.3
        centre = np.array([4.0 * np.cos(a), 4.0 * np.sin(a), 1.5])
        R = look_at_rotation(centre, ROOT)
        K = np.array([[1500.0, 0.0, 543.5], [0.0, 1500.0, 959.5], [0.0, 0.0, 1.0]])
        cams.append(PinholeCamera(f"p{k}", (1088, 1920), K, np.zeros(5), R, -R @ centre))
    pose, root = _pose()
    kp = forward_kinematics(model, pose, root).keypoints
    drawer = OverlayDrawer(cams, model)
    frame = drawer.draw([np.full((1920, 1088, 3), 60, np.uint8)] * 4, kp, pose, root)
    assert frame.shape == (drawer.layout.header + 540, 1224, 3)
    assert _check_dots(frame, drawer.layout, cams, _reference_skeleton(kp[0]), drawer.radius, drawer.layout.scales) > 20
