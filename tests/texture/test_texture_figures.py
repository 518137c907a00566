"""Texture figures (§3.8): the textured body from several views (Fig. 7 form) and the progression (Fig. 8 form)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.errors import MvposeError
from mvpose.render.body_mesh import BodyMesh
from mvpose.texture.texture_figures import (
    BACKGROUND_BGR,
    progression_image,
    render_textured_body,
    view_camera,
    write_progression_figure,
    write_textured_body_figure,
)
from mvpose.texture.texture_model import TextureModel
from tests.texture.test_texture_acquisition import PALETTE_BGR, POSE_DOWN_DEG, ROOT, paint_images, ring_cameras


@pytest.fixture(scope="module")
def model():
    return load_body_model()


@pytest.fixture(scope="module")
def learnt(model):
    """A model learnt from painted images (torso red, left arm blue, right arm green) and its first snapshot."""
    mesh = BodyMesh.from_model(model, 32, 48)
    cams = ring_cameras([0, 120, 240])
    images = paint_images(model, mesh, POSE_DOWN_DEG, ROOT, cams)
    tm = TextureModel.from_model(model)
    tm.update(images, cams, np.radians(POSE_DOWN_DEG), ROOT)
    first = tm.copy()
    for _ in range(2):
        tm.update(images, cams, np.radians(POSE_DOWN_DEG), ROOT)
    return tm, first


def test_textured_body_figure_is_written(tmp_path, learnt):
    tm, _ = learnt
    path = tmp_path / "fig7.png"
    fig = write_textured_body_figure(path, tm, np.radians(POSE_DOWN_DEG), ROOT, size=(200, 260))
    back = cv2.imread(str(path))
    assert back is not None and back.shape == (260, 4 * 200 + 3 * 4, 3)
    np.testing.assert_array_equal(back, fig)
    assert len(np.unique(back.reshape(-1, 3), axis=0)) > 50  # shaded colours, not one flat colour
    front = back[:, :200].reshape(-1, 3).astype(int)
    # the torso's red is shown non-normalised (about the painted colour, shaded)
    torso_red = np.abs(front - PALETTE_BGR[0].astype(int)).max(axis=1) < 60
    assert torso_red.mean() > 0.05


def test_front_view_shows_each_part_in_its_painted_colour(model, learnt):
    tm, _ = learnt
    cam = view_camera(ROOT, 0.0, 0.0, size=(200, 260))
    img = render_textured_body(tm, np.radians(POSE_DOWN_DEG), ROOT, cam, shading=0.0)
    from mvpose.body.kinematics import forward_kinematics
    from mvpose.render.rasterize import render_silhouette

    T = forward_kinematics(model, np.radians(POSE_DOWN_DEG), ROOT).part_transforms[0]
    labels = render_silhouette(BodyMesh.from_model(model, 32, 48), T, cam).labels
    np.testing.assert_array_equal(img[labels < 0], np.broadcast_to(BACKGROUND_BGR, img[labels < 0].shape))
    for b in (0, 3, 6):  # torso, left upper arm, right upper arm, seen from the front
        px = img[labels == b].astype(int)
        close = np.abs(px - PALETTE_BGR[b].astype(int)).max(axis=1) <= 2
        assert close.mean() > 0.8, b


def test_untextured_parts_are_white(model):
    tm = TextureModel.from_model(model)
    cam = view_camera(ROOT, 0.0, 30.0, size=(120, 160))
    img = render_textured_body(tm, np.radians(POSE_DOWN_DEG), ROOT, cam, shading=0.0)
    body = np.any(img != np.array(BACKGROUND_BGR, np.uint8), axis=2)
    assert body.mean() > 0.05
    assert np.all(img[body] == 255)


def test_progression_figure_is_written(tmp_path, learnt):
    tm, first = learnt
    path = tmp_path / "fig8.png"
    fig = write_progression_figure(path, [(15, first), (17, tm.mean_maps())], texel_px=3)
    back = cv2.imread(str(path))
    assert back is not None and back.shape == fig.shape
    row_h = 32 * 3 + 2 * 6
    width = 70 + 3 * (32 + 8 + 16 + 2 * (16 + 16 + 8)) + 6 * 10
    assert back.shape == (2 * row_h, width, 3)
    assert len(np.unique(back.reshape(-1, 3), axis=0)) > 10
    # the torso tile of the first row: painted red where textured, white where not
    tile = back[6 : 6 + 96, 76 : 76 + 96].reshape(-1, 3).astype(int)
    red = np.abs(tile - PALETTE_BGR[0].astype(int)).max(axis=1) <= 2
    white = np.all(tile == 255, axis=1)
    assert red.mean() > 0.5 and white.any() and (red | white).mean() > 0.95
    img = progression_image([(1, tm)], part_names=["torso", "head"], texel_px=2)
    assert img.shape == (32 * 2 + 12, 70 + 64 + 32 + 18, 3)


def test_figure_errors(tmp_path, learnt):
    tm, _ = learnt
    with pytest.raises(MvposeError, match=r"\.png"):
        write_progression_figure(tmp_path / "x.jpg", [(1, tm)])
    with pytest.raises(MvposeError, match="at least one"):
        progression_image([])
    with pytest.raises(MvposeError, match="mean map"):
        progression_image([(1, {"torso": np.zeros((4, 4))})])
