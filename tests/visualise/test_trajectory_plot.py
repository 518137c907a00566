"""The 3D keypoint trajectory plot."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mvpose.body.kinematics import keypoints
from mvpose.visualise import RenderError
from mvpose.visualise.trajectory_plot import _axes_order, plot_keypoint_trajectories
from tests.visualise.conftest import POSE_DEG, ROOT


def _track(model, n=12):
    pose = np.tile(np.radians(POSE_DEG), (n, 1))
    pose[:, 6] += np.linspace(0.0, 1.2, n)
    root = ROOT + np.outer(np.linspace(0.0, 0.5, n), [1.0, 0.2, 0.0])
    return keypoints(model, pose, root)


def test_plot_is_written_with_gaps(tmp_path, model):
    kp = _track(model)
    kp[4:6] = np.nan  # frames without an estimate
    path = plot_keypoint_trajectories(tmp_path / "t.png", np.arange(10, 22), kp)
    image = cv2.imread(str(path))
    assert image is not None and image.shape[0] > 400 and image.shape[1] > 400
    assert image.std() > 5  # not a blank canvas


def test_plot_without_any_estimate(tmp_path):
    path = plot_keypoint_trajectories(tmp_path / "empty.png", np.arange(3), np.full((3, 8, 3), np.nan))
    assert cv2.imread(str(path)) is not None


@pytest.mark.parametrize("up", ["+X", "-X", "+Y", "-Y", "+Z", "-Z", "z"])
def test_up_axis_is_vertical_and_right_handed(up):
    order, signs, labels = _axes_order(up)
    basis = np.zeros((3, 3))
    for row, (k, s) in enumerate(zip(order, signs, strict=True)):
        basis[row, k] = s
    assert np.linalg.det(basis) == pytest.approx(1.0)
    assert "xyz"[order[2]] == up[-1].lower() and (signs[2] < 0) == up.startswith("-")
    assert labels[2].endswith(f"world {up[-1].lower()} (m)")


def test_bad_inputs():
    with pytest.raises(RenderError, match="up_axis"):
        _axes_order("W")
    with pytest.raises(RenderError, match=r"\(N, 8, 3\)"):
        plot_keypoint_trajectories("x.png", np.arange(2), np.zeros((2, 7, 3)))
