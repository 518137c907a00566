"""Fixtures for the camera tests: random cameras looking at a capture volume."""

from __future__ import annotations

import numpy as np
import pytest

from tests.cameras.camera_factory import random_camera, random_rig


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20120101)


@pytest.fixture
def camera(rng):
    return random_camera(rng, "cam_a")


@pytest.fixture
def rig(rng):
    return random_rig(rng, 4)
