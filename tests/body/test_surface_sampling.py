"""Tests of mvpose.body.surface_sampling (paper §3.2; Pilu & Fisher 1995)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.special import beta

from mvpose.body.superquadric import closed_form_volume, inside_outside
from mvpose.body.surface_sampling import (
    cross_section_length,
    equal_distance_angles,
    meridian_length,
    sample_surface,
    sample_surface_linear,
    tessellate,
)

SQUARISH = (0.10, 0.14, 0.20, 0.3, 0.3, 0.0, 0.1)
ROUND = (0.10, 0.15, 0.30, 1.0, 1.0, 0.0, 0.0)
PARAMS = [
    ROUND,
    SQUARISH,
    (0.11, 0.165, 0.27, 0.5, 0.7, 0.0, 0.12),
    (0.05, 0.05, 0.16, 0.8, 1.0, 0.15, 0.15),
    (0.10, 0.10, 0.10, 0.1, 0.1, 0.0, 0.0),
]


def _cv(d):
    return float(d.std() / d.mean())


@pytest.mark.parametrize("params", PARAMS)
def test_grid_layout_and_surface(params):
    g = sample_surface(params, 0.01)
    nu, nv = g.shape
    assert g.points.shape == g.normals.shape == (nu, nv, 3)
    assert g.u[0] == -np.pi / 2 and g.u[-1] == np.pi / 2 and np.all(np.diff(g.u) > 0)
    assert g.v[0] == -np.pi and np.all(np.diff(g.v) > 0) and g.v[-1] < np.pi
    assert_allclose(inside_outside(params, g.points.reshape(-1, 3)), 1.0, atol=1e-9)
    assert_allclose(np.linalg.norm(g.normals, axis=2), 1.0, atol=1e-12)
    # poles: every v gives the same point
    assert_allclose(g.points[0], np.broadcast_to(g.points[0, 0], (nv, 3)), atol=1e-15)
    assert_allclose(g.points[-1], np.broadcast_to(g.points[-1, 0], (nv, 3)), atol=1e-15)


@pytest.mark.parametrize("params", [SQUARISH, ROUND])
def test_equal_distance_spacing_is_more_uniform_than_linear(params):
    spacing = 0.01
    g = sample_surface(params, spacing)
    lin = sample_surface_linear(params, g.shape[0] - 1, g.shape[1])
    # along u (meridians, every column)
    du_eq = np.linalg.norm(np.diff(g.points, axis=0), axis=2)
    du_lin = np.linalg.norm(np.diff(lin.points, axis=0), axis=2)
    assert _cv(du_eq) < 0.12
    assert _cv(du_eq) < 0.3 * _cv(du_lin)
    # along v on the widest ring (the equator)
    eq = int(np.argmin(np.abs(g.u)))
    ring_eq = g.points[eq]
    ring_lin = lin.points[int(np.argmin(np.abs(lin.u)))]
    dv_eq = np.linalg.norm(np.roll(ring_eq, -1, 0) - ring_eq, axis=1)
    dv_lin = np.linalg.norm(np.roll(ring_lin, -1, 0) - ring_lin, axis=1)
    assert _cv(dv_eq) < 0.05
    assert _cv(dv_eq) < 0.3 * _cv(dv_lin)
    # neighbour distance is about the requested spacing
    assert abs(np.median(du_eq[:, 0]) / spacing - 1) < 0.15
    assert abs(np.median(dv_eq) / spacing - 1) < 0.15


def test_arc_lengths_closed_form():
    # meridian of a sphere of radius r: pi r; perimeter of an ellipse ~ Ramanujan
    r = 0.12
    assert_allclose(meridian_length((r, r, r, 1, 1, 0, 0)), np.pi * r, rtol=1e-6)
    a, b = 0.1, 0.25
    h = ((a - b) / (a + b)) ** 2
    ram = np.pi * (a + b) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h)))
    assert_allclose(cross_section_length((a, b, 0.3, 1, 1, 0, 0)), ram, rtol=1e-6)
    # a square (e2 -> 0) has perimeter 8 a
    assert_allclose(cross_section_length((0.1, 0.1, 0.1, 1, 0.02, 0, 0)), 0.8, rtol=0.01)


def _edges_and_volume(verts, tris):
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    vol = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
    return directed, vol


@pytest.mark.parametrize("sampling", ["equal_distance", "linear"])
@pytest.mark.parametrize("params", PARAMS)
def test_tessellation_closed_and_outward(params, sampling):
    n_u, n_v = 17, 23
    verts, tris = tessellate(params, n_u, n_v, sampling=sampling)
    assert verts.shape == (n_v * (n_u - 1) + 2, 3)
    assert tris.shape == (2 * n_v * (n_u - 1), 3) and tris.dtype == np.int32
    assert tris.min() == 0 and tris.max() == verts.shape[0] - 1
    directed, vol = _edges_and_volume(verts, tris)
    _, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2)  # closed: every edge in exactly 2 triangles
    assert np.unique(directed, axis=0).shape[0] == directed.shape[0]  # consistent winding
    assert vol > 0  # outward
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    n = np.cross(b - a, c - a)
    assert np.all(np.einsum("ij,ij->i", n, (a + b + c) / 3) > 0)  # star-shaped about the origin
    assert_allclose(inside_outside(params, verts), 1.0, atol=1e-9)


@pytest.mark.parametrize("params", PARAMS)
def test_tessellated_volume_converges_to_closed_form(params):
    verts, tris = tessellate(params, 200, 200)
    _, vol = _edges_and_volume(verts, tris)
    a1, a2, a3, e1, e2, tx, ty = params
    if tx == ty == 0:
        untapered = 2 * a1 * a2 * a3 * e1 * e2 * beta(e1 / 2 + 1, e1) * beta(e2 / 2, e2 / 2)
        assert_allclose(vol, untapered, rtol=0.01)
    if e1 == e2 == 1 and tx == ty == 0:
        assert_allclose(vol, 4 / 3 * np.pi * a1 * a2 * a3, rtol=0.01)
    assert_allclose(vol, closed_form_volume(params), rtol=0.01)
    coarse = _edges_and_volume(*tessellate(params, 20, 20))[1]
    assert abs(vol / closed_form_volume(params) - 1) < abs(coarse / closed_form_volume(params) - 1)


def test_equal_distance_angles_counts():
    u, v = equal_distance_angles(SQUARISH, 9, 12)
    assert u.shape == (10,) and v.shape == (12,)


def test_invalid_arguments_raise():
    with pytest.raises(ValueError, match="spacing"):
        sample_surface(ROUND, 0.0)
    with pytest.raises(ValueError, match="n_u"):
        tessellate(ROUND, 1, 10)
    with pytest.raises(ValueError, match="sampling"):
        tessellate(ROUND, 10, 10, sampling="random")
    with pytest.raises(ValueError, match="n_v"):
        sample_surface_linear(ROUND, 4, 2)
