"""Fixtures of the renderer tests: the generic body, a few fixed poses, hand-built cameras."""

from __future__ import annotations

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import forward_kinematics
from mvpose.cameras.orthographic import OrthographicCamera
from mvpose.cameras.pinhole import PinholeCamera
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.rim_vertices import ContourSampler

#: Fixed poses (degrees, eq. 3 order): upright arms down, arms raised/bent, turned and leaning.
POSES_DEG = np.array(
    [
        [90, 90, 0, 0, 0, 0, 10, 0, 10, 0, 10, 0, 10],
        [90, 90, 0, 0, 0, 30, 40, 0, 60, 20, 30, 10, 45],
        [84, 98, 35, -15, 20, 100, 80, 30, 90, -20, 120, -40, 30],
    ],
    dtype=np.float64,
)
ROOT = np.array([0.1, -0.2, 1.2])


def look_at(centre, target) -> np.ndarray:
    """World->camera rotation (OpenCV axes) of a camera at ``centre`` facing ``target``."""
    z = np.asarray(target, float) - np.asarray(centre, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.vstack([x, y, z])


def pinhole_at(centre, target=ROOT, f=800.0, size=(640, 480), dist=None, name="cam") -> PinholeCamera:
    """PinholeCamera built by hand from K, R, t (t = -R c)."""
    w, h = size
    K = np.array([[f, 0.0, w / 2 - 3.5], [0.0, f * 1.01, h / 2 + 2.25], [0.0, 0.0, 1.0]])
    R = look_at(centre, target)
    return PinholeCamera(name, size, K, np.zeros(5) if dist is None else dist, R, -R @ np.asarray(centre))


@pytest.fixture(scope="session")
def model():
    return load_body_model()


@pytest.fixture(scope="session")
def fk(model):
    """ForwardKinematics of the fixed poses (N = 3) at ROOT."""
    poses = np.radians(POSES_DEG)
    return forward_kinematics(model, poses, np.tile(ROOT, (len(poses), 1)))


@pytest.fixture(scope="session")
def mesh(model):
    return BodyMesh.from_model(model, 16, 24)


@pytest.fixture(scope="session")
def sampler(model):
    return ContourSampler.from_model(model, 0.01)


@pytest.fixture(scope="session")
def pinhole():
    """A camera about 4 m in front of and above the body, no distortion."""
    return pinhole_at([3.8, 1.2, 1.9])


@pytest.fixture(scope="session")
def pinhole_distorted():
    return pinhole_at([-1.5, 3.6, 2.1], f=700.0, dist=np.array([-0.25, 0.08, 1e-3, -5e-4, -0.01]), name="dist")


@pytest.fixture(scope="session")
def ortho():
    """Orthographic exemplar camera: about 100 px per body height, body centred."""
    base = OrthographicCamera.for_azimuth(0.7, 0.15, 1.0, (128, 128))
    R = base.R
    scale = 100.0
    centre_cam = R @ ROOT
    return OrthographicCamera(R, scale, (63.5 - scale * centre_cam[0], 72.0 - scale * centre_cam[1]), (128, 128))
