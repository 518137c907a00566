"""Fixtures for the export tests: seeded pose tables made with the forward kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.sequence.pose_table import PoseTable

FRAME_RATE = 60.0


@pytest.fixture(scope="session")
def body():
    return load_body_model()


def random_poses(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Poses spread over (and beyond) Table 5's ranges, radians; roots in metres."""
    lo = np.radians([60, 70, -180, -40, -60, -45, 0, -80, 0, -45, 0, -80, 0])
    hi = np.radians([110, 110, 180, 30, 60, 144, 160, 100, 140, 144, 160, 100, 140])
    poses = rng.uniform(lo, hi, (n, 13))
    roots = rng.uniform([-2.0, -2.0, 0.9], [2.0, 2.0, 1.4], (n, 3))
    return poses, roots


def make_table(body, rng, n: int = 12, missing=(3, 7), estimates: bool = True, first_frame: int = 5) -> PoseTable:
    """n frames from ``first_frame``; frames at the indices ``missing`` have no estimate."""
    poses, roots = random_poses(rng, n)
    kp = keypoints(body, poses, roots)
    frame = np.arange(first_frame, first_frame + n)
    person = np.zeros(n, dtype=np.int64)
    ll = rng.normal(-50.0, 5.0, n)
    rank = np.zeros(n, dtype=np.int64)
    source = np.array(["detection"] * n, dtype="<U10")
    source[1::2] = "prediction"
    for i in missing:
        poses[i], roots[i], kp[i] = np.nan, np.nan, np.nan
        person[i], ll[i], rank[i], source[i] = -1, np.nan, -1, ""
    extra = {"log_likelihood": ll, "rank": rank, "source": source} if estimates else {}
    return PoseTable(frame=frame, time=frame / FRAME_RATE, person=person, pose=poses, root=roots, keypoints=kp, **extra)


@pytest.fixture
def table(body):
    return make_table(body, np.random.default_rng(2012))
