"""Tests of mvpose.body.superquadric (paper §3.2, eq. 1)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad
from scipy.optimize import brentq
from scipy.special import beta

from mvpose.body.superquadric import (
    bounding_radius,
    check_params_table,
    closed_form_volume,
    inside_outside,
    inside_outside_gradient,
    surface_normals,
    surface_points,
)
from mvpose.body.surface_sampling import tessellate
from tests.body.naive_collision import inside_outside_naive, winding_number

# round, squarish, mixed, tapered, very square, pinched-ish
PARAMS = [
    (0.10, 0.20, 0.30, 1.0, 1.0, 0.0, 0.0),
    (0.11, 0.165, 0.27, 0.3, 0.3, 0.0, 0.0),
    (0.11, 0.165, 0.27, 0.5, 0.7, 0.0, 0.12),
    (0.05, 0.05, 0.16, 0.8, 1.0, 0.15, -0.3),
    (0.10, 0.08, 0.12, 0.1, 0.15, 0.4, 0.2),
    (0.07, 0.09, 0.05, 1.6, 1.8, -0.2, 0.1),
]
SINGULAR_U = np.array([-np.pi / 2, 0.0, np.pi / 2])
SINGULAR_V = np.array([-np.pi, -np.pi / 2, 0.0, np.pi / 2, np.pi])


def _random_uv(rng, m):
    u = rng.uniform(-np.pi / 2, np.pi / 2, m)
    v = rng.uniform(-np.pi, np.pi, m)
    uu, vv = np.meshgrid(SINGULAR_U, SINGULAR_V, indexing="ij")
    return np.concatenate([u, uu.ravel()]), np.concatenate([v, vv.ravel()])


@pytest.mark.parametrize("params", PARAMS)
def test_surface_points_satisfy_inside_outside(params):
    rng = np.random.default_rng(1)
    u, v = _random_uv(rng, 2000)
    pts = surface_points(params, u, v)
    f = inside_outside(params, pts)
    assert_allclose(f, 1.0, atol=1e-9)
    assert_allclose(inside_outside_naive(params, pts), f, rtol=1e-12)


@pytest.mark.parametrize("params", [*PARAMS, (0.05, 0.05, 0.16, 0.6, 1.0, 0.15, 0.15), (0.05, 0.055, 0.06, 1, 1, 0, 0)])
def test_fast_inside_outside_equals_the_plain_one_to_rounding(params):
    """The rim's F (x**2 as x*x, x**1 as x) against the plain kernel (itself tested against the naive formula)."""
    from mvpose.body._superquadric_kernels import inside_outside_fast, inside_outside_scalar

    rng = np.random.default_rng(4)
    pts = rng.uniform(-0.4, 0.4, (3000, 3))
    fast = np.array([inside_outside_fast(*params, *p) for p in pts])
    plain = np.array([inside_outside_scalar(*params, *p) for p in pts])
    assert_allclose(fast, plain, rtol=1e-14)


def test_ellipsoid_closed_form():
    a1, a2, a3 = 0.1, 0.2, 0.3
    rng = np.random.default_rng(2)
    u, v = _random_uv(rng, 500)
    pts = surface_points((a1, a2, a3, 1, 1, 0, 0), u, v)
    expect = np.stack([a1 * np.cos(u) * np.cos(v), a2 * np.cos(u) * np.sin(v), a3 * np.sin(u)], 1)
    assert_allclose(pts, expect, atol=1e-15)
    nrm = surface_normals((a1, a2, a3, 1, 1, 0, 0), u, v)
    grad = expect / np.array([a1, a2, a3]) ** 2  # ellipsoid normal: (x/a1^2, y/a2^2, z/a3^2)
    assert_allclose(nrm, grad / np.linalg.norm(grad, axis=1, keepdims=True), atol=1e-12)


def _fd_gradient(params, pts, h=1e-7):
    g = np.empty_like(pts)
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        g[:, k] = (inside_outside_naive(params, pts + d) - inside_outside_naive(params, pts - d)) / (2 * h)
    return g


@pytest.mark.parametrize("params", PARAMS)
def test_normals_match_numerical_gradient(params):
    rng = np.random.default_rng(3)
    # generic angles, away from the signed-power singularities where FD is poor
    u = rng.uniform(0.05, np.pi / 2 - 0.05, 300) * rng.choice([-1, 1], 300)
    v = rng.uniform(0.05, np.pi / 2 - 0.05, 300) + rng.integers(0, 4, 300) * np.pi / 2 - np.pi
    pts = surface_points(params, u, v)
    nrm = surface_normals(params, u, v)
    g = _fd_gradient(params, pts)
    assert_allclose(nrm, g / np.linalg.norm(g, axis=1, keepdims=True), atol=1e-5)
    # and the cross product of the finite-difference partial derivatives
    h = 1e-6
    du = (surface_points(params, u + h, v) - surface_points(params, u - h, v)) / (2 * h)
    dv = (surface_points(params, u, v + h) - surface_points(params, u, v - h)) / (2 * h)
    cr = np.cross(du, dv)
    cr /= np.linalg.norm(cr, axis=1, keepdims=True)
    assert_allclose(np.abs(np.einsum("ij,ij->i", cr, nrm)), 1.0, atol=1e-6)


@pytest.mark.parametrize("params", PARAMS)
def test_normals_finite_unit_outward_everywhere(params):
    rng = np.random.default_rng(4)
    u, v = _random_uv(rng, 1000)
    nrm = surface_normals(params, u, v)
    assert np.all(np.isfinite(nrm))
    assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-12)
    pts = surface_points(params, u, v)
    # outward: moving along the normal leaves the solid
    assert np.all(inside_outside(params, pts + 1e-4 * nrm) > 1.0)
    assert np.all(inside_outside(params, pts - 1e-4 * nrm) < 1.0)
    poles = surface_normals(params, np.array([-np.pi / 2, np.pi / 2]), np.array([0.3, -2.0]))
    assert_allclose(poles, [[0, 0, -1], [0, 0, 1]], atol=1e-15)


@pytest.mark.parametrize("params", PARAMS)
def test_inside_outside_gradient_matches_finite_differences(params):
    rng = np.random.default_rng(5)
    pts = rng.uniform(-1, 1, (400, 3)) * np.array(params[:3]) * 1.3
    g = inside_outside_gradient(params, pts)
    fd = _fd_gradient(params, pts, h=1e-8)
    assert_allclose(g, fd, rtol=1e-5, atol=1e-4 * np.abs(fd).max())


@pytest.mark.parametrize("params", PARAMS)
def test_taper_half_width(params):
    a1, a2, a3, e1, _e2, tx, ty = params
    for s in (-0.8, -0.3, 0.0, 0.45, 0.9):
        width = (1.0 - abs(s) ** (2 / e1)) ** (e1 / 2)  # untapered radius profile at z = a3 s
        u = np.arcsin(np.sign(s) * abs(s) ** (1 / e1))
        p = surface_points(params, np.array([u, u]), np.array([0.0, np.pi / 2]))
        assert_allclose(p[:, 2], a3 * s, atol=1e-15)
        assert_allclose(p[0, 0], a1 * (1 + tx * s) * width, rtol=1e-12)
        assert_allclose(p[1, 1], a2 * (1 + ty * s) * width, rtol=1e-12)
        # independent: root of F(x, 0, a3 s) = 1 along +x
        root = brentq(
            lambda x, s=s: inside_outside_naive(params, np.array([[x, 0.0, a3 * s]]))[0] - 1.0,
            0.0,
            3 * a1,
        )
        assert_allclose(root, a1 * (1 + tx * s) * width, rtol=1e-10)


@pytest.mark.parametrize("params", PARAMS[:5])
def test_inside_outside_vs_mesh_winding_number(params):
    rng = np.random.default_rng(6)
    verts, tris = tessellate(params, 60, 60)
    pts = rng.uniform(-1, 1, (300, 3)) * np.array(params[:3]) * 1.4
    f = inside_outside(params, pts)
    clear = np.abs(f - 1.0) > 0.08  # mesh chords lie within the surface: skip near-surface points
    w = winding_number(verts, tris, pts[clear])
    assert np.all(np.abs(w - np.round(w)) < 0.05)
    assert_allclose(np.round(w), (f[clear] < 1.0).astype(float))
    assert clear.sum() > 200


@pytest.mark.parametrize("params", PARAMS)
def test_bounding_radius_contains_surface(params):
    rng = np.random.default_rng(7)
    u, v = _random_uv(rng, 200_000)
    r = np.linalg.norm(surface_points(params, u, v), axis=1).max()
    rb = bounding_radius(params)
    assert rb >= r
    assert rb <= 1.01 * r


@pytest.mark.parametrize("params", PARAMS)
def test_closed_form_volume_vs_quadrature(params):
    a1, a2, a3, e1, e2, tx, ty = params
    area0 = a1 * a2 * e2 * beta(e2 / 2, e2 / 2)  # area of the unit-scaled cross-section

    def area(z):
        return area0 * (1 + tx * z / a3) * (1 + ty * z / a3) * (1 - abs(z / a3) ** (2 / e1)) ** e1

    vol = sum(quad(area, lo, hi, epsabs=0.0, epsrel=1e-11, limit=200)[0] for lo, hi in ((-a3, 0.0), (0.0, a3)))
    assert_allclose(closed_form_volume(params), vol, rtol=1e-7)
    if e1 == e2 == 1 and tx == ty == 0:
        assert_allclose(closed_form_volume(params), 4 / 3 * np.pi * a1 * a2 * a3, rtol=1e-12)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ((0.1, 0.1, 0.1, 1, 1, 0), "shape"),
        ((0.0, 0.1, 0.1, 1, 1, 0, 0), "a1"),
        ((0.1, 0.1, 0.1, 0.0, 1, 0, 0), "e1"),
        ((0.1, 0.1, 0.1, 1, 2.5, 0, 0), "e2"),
        ((0.1, 0.1, 0.1, 1, 1, 1.0, 0), "tx"),
        ((0.1, 0.1, np.nan, 1, 1, 0, 0), "finite"),
    ],
)
def test_invalid_params_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        surface_points(bad, np.zeros(1), np.zeros(1))


def test_invalid_inputs_raise():
    p = PARAMS[0]
    with pytest.raises(ValueError, match="u and v"):
        surface_points(p, np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="points"):
        inside_outside(p, np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"sq_params\[1\]: a2"):
        check_params_table([p, (0.1, -1, 0.1, 1, 1, 0, 0)])
