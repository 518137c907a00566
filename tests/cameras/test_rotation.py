"""Rodrigues conversions against cv2.Rodrigues."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from mvpose.cameras.rotation import matrix_to_rodrigues, rodrigues_to_matrix


def _random_rvecs(rng, n):
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * rng.uniform(0, np.pi, (n, 1))


def test_rodrigues_to_matrix_matches_cv2(rng):
    for r in _random_rvecs(rng, 200):
        assert_allclose(rodrigues_to_matrix(r), cv2.Rodrigues(r)[0], rtol=0, atol=1e-14)


def test_matrix_to_rodrigues_round_trip(rng):
    for r in _random_rvecs(rng, 200):
        R = rodrigues_to_matrix(r)
        assert_allclose(matrix_to_rodrigues(R), r, rtol=0, atol=1e-12)
        assert_allclose(matrix_to_rodrigues(R), cv2.Rodrigues(R)[0].ravel(), rtol=0, atol=1e-8)


@pytest.mark.parametrize("angle", [0.0, 1e-14, 1e-8, np.pi / 2, np.pi - 1e-9, np.pi])
def test_matrix_to_rodrigues_edge_angles(rng, angle):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    r = axis * angle
    back = matrix_to_rodrigues(rodrigues_to_matrix(r))
    # at pi, r and -r are the same rotation
    assert_allclose(rodrigues_to_matrix(back), rodrigues_to_matrix(r), rtol=0, atol=1e-14)
    assert np.linalg.norm(back) <= np.pi + 1e-15
    if angle < np.pi - 1e-6:
        assert_allclose(back, r, rtol=0, atol=1e-9)
