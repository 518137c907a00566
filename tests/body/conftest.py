import numpy as np
import pytest

from mvpose.body.body_model import load_body_model


@pytest.fixture(scope="session")
def body():
    return load_body_model()


@pytest.fixture(scope="session")
def random_poses():
    """Seeded poses spread over (and a little beyond) Table 5's ranges, radians; roots in metres."""
    rng = np.random.default_rng(7)
    lo = np.radians([70, 75, -180, -35, -35, -50, 10, -85, 0, -50, 10, -85, 0])
    hi = np.radians([95, 105, 180, 5, 35, 150, 150, 105, 145, 150, 150, 105, 145])
    poses = rng.uniform(lo, hi, size=(12, 13))
    roots = rng.uniform([-2, -2, 0.9], [2, 2, 1.4], size=(12, 3))
    return poses, roots
