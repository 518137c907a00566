"""Texel grids of the texture maps (§3.8, Appendix A.6): resolutions, surface points, orientation, bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mvpose.body.body_model import PART_NAMES, load_body_model
from mvpose.body.superquadric import inside_outside, surface_normals, surface_points
from mvpose.errors import MvposeError
from mvpose.texture.texture_layout import DEFAULT_RESOLUTIONS, TextureLayout, occlusion_bounds, resolve_resolutions


@pytest.fixture(scope="module")
def model():
    return load_body_model()


@pytest.fixture(scope="module")
def layout(model):
    return TextureLayout.from_model(model)


def test_default_resolutions_are_appendix_a6(layout):
    sides = dict(zip(layout.part_names, layout.resolutions.tolist(), strict=True))
    assert sides == {
        "torso": 32,
        "neck": 8,
        "head": 16,
        "l_upper_arm": 16,
        "l_lower_arm": 16,
        "l_hand": 8,
        "r_upper_arm": 16,
        "r_lower_arm": 16,
        "r_hand": 8,
    }
    assert layout.part_names == PART_NAMES
    assert layout.n_texels == 32 * 32 + 8 * 8 + 16 * 16 + 2 * (16 * 16 + 16 * 16 + 8 * 8)
    np.testing.assert_array_equal(np.diff(layout.offsets), layout.resolutions**2)
    assert DEFAULT_RESOLUTIONS["torso"] == 32


def test_resolution_overrides_and_errors():
    res = resolve_resolutions({"hand": 4, "r_hand": 6, "torso": 20})
    sides = dict(zip(PART_NAMES, res.tolist(), strict=True))
    assert sides["l_hand"] == 4 and sides["r_hand"] == 6 and sides["torso"] == 20 and sides["head"] == 16
    with pytest.raises(MvposeError, match="unknown body part 'tail'"):
        resolve_resolutions({"tail": 8})
    with pytest.raises(MvposeError, match="whole number"):
        resolve_resolutions({"torso": 0})
    with pytest.raises(MvposeError, match="whole number"):
        resolve_resolutions({"torso": 2.5})


def test_texels_lie_on_the_surface_with_its_normals(model, layout):
    for b in range(layout.n_parts):
        sl = layout.part_slice(b)
        sq = model.sq_params[b]
        np.testing.assert_allclose(inside_outside(sq, layout.points[sl]), 1.0, atol=1e-9)
        np.testing.assert_allclose(layout.points[sl], surface_points(sq, layout.u[sl], layout.v[sl]))
        np.testing.assert_allclose(layout.normals[sl], surface_normals(sq, layout.u[sl], layout.v[sl]))
        np.testing.assert_allclose(np.linalg.norm(layout.normals[sl], axis=1), 1.0, atol=1e-12)
        assert np.all(layout.part[sl] == b)


def test_map_orientation_rows_top_down_columns_around(layout):
    torso = layout.to_maps(layout.points)["torso"]  # (32, 32, 3)
    z = torso[..., 2]
    assert np.all(np.diff(z.mean(axis=1)) < 0)  # row 0 at +z (top of the torso), decreasing down the rows
    v = layout.to_maps(layout.v)["torso"]
    assert np.all(np.diff(v, axis=1) > 0) and v[0, 0] < -3.0 and v[0, -1] > 3.0  # v from -π to π
    mid = torso[16, 15:17]  # the centre columns straddle v = 0: local +x, the front
    assert np.all(mid[:, 0] > 0.9 * np.abs(torso[16, :, 0]).max())


def test_texel_centres_are_at_equal_arc_length_along_the_meridian(model, layout):
    # neck: e1 = e2 = 1, no taper; its meridian profile is the ellipse (r, z) = (a cos u, a3 sin u), a = mean(a1, a2)
    b = layout.part_index("neck")
    a1, a2, a3 = model.sq_params[b, :3]
    a = 0.5 * (a1 + a2)
    u = np.linspace(-math.pi / 2, math.pi / 2, 200001)
    seg = np.hypot(np.diff(a * np.cos(u)), np.diff(a3 * np.sin(u)))
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    r = int(layout.resolutions[b])
    rows = layout.to_maps(layout.u)["neck"][:, 0][::-1]  # bottom-up
    frac = np.interp(rows, u, arc) / arc[-1]
    np.testing.assert_allclose(frac, (np.arange(r) + 0.5) / r, atol=2e-3)


def test_subset_takes_every_stride_th_row_and_column(layout):
    assert layout.subset(1).shape == (layout.n_texels,)
    sub = layout.subset(2)
    # 16 x 16 of the torso, 8 x 8 of 16-maps, 4 x 4 of 8-maps
    assert sub.size == 16 * 16 + 4 * 4 + 8 * 8 + 2 * (8 * 8 + 8 * 8 + 4 * 4)
    assert np.all(layout.row[sub] % 2 == 1) and np.all(layout.col[sub] % 2 == 1)
    assert np.all(np.diff(sub) > 0)
    small = TextureLayout.from_model(load_body_model(), {"hand": 1})
    hand = small.part_index("l_hand")
    assert np.isin(small.offsets[hand], small.subset(4))  # a map smaller than the stride keeps one texel
    with pytest.raises(MvposeError, match="stride"):
        layout.subset(0)


def test_local_points_map_back_to_their_texel(layout):
    for b in range(layout.n_parts):
        sl = layout.part_slice(b)
        own = np.arange(sl.start, sl.stop)
        pts = layout.points[sl]
        np.testing.assert_array_equal(layout.texel_of_local_points(b, pts), own)
        # points slightly off the surface (a tessellated mesh) along the ray from the part's centre as well
        for scale in (0.97, 1.03):
            np.testing.assert_array_equal(layout.texel_of_local_points(b, pts * scale), own)


def test_to_maps_and_from_maps_round_trip(layout):
    rng = np.random.default_rng(0)
    values = rng.normal(size=(layout.n_texels, 3))
    maps = layout.to_maps(values)
    assert maps["head"].shape == (16, 16, 3)
    np.testing.assert_array_equal(layout.from_maps(maps, (3,)), values)
    i = layout.offsets[2] + 3 * 16 + 5
    np.testing.assert_array_equal(maps["head"][3, 5], values[i])
    with pytest.raises(MvposeError, match="shape"):
        layout.from_maps({**maps, "head": np.zeros((8, 8, 3))}, (3,))


def test_occlusion_bounds_enclose_and_are_enclosed(model):
    rng = np.random.default_rng(3)
    for b in range(model.n_parts):
        sq = model.sq_params[b]
        bounds = occlusion_bounds(sq)
        assert bounds.shape == (14,)
        s_in, s_out, radius = bounds[:3]
        outer, inner, cone = bounds[3:6], bounds[6:9], bounds[9:]
        u = rng.uniform(-math.pi / 2, math.pi / 2, 20000)
        v = rng.uniform(-math.pi, math.pi, 20000)
        surf = surface_points(sq, u, v)
        ell = np.sqrt(((surf / sq[:3]) ** 2).sum(axis=1))
        assert ell.max() < s_out and ell.min() > s_in
        assert np.all(np.abs(surf) <= outer) and np.linalg.norm(surf, axis=1).max() <= radius
        # random points of the inner ellipsoid and the inner box lie inside the part
        d = rng.normal(size=(20000, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        in_ell = d * rng.uniform(0, 1, (20000, 1)) ** (1 / 3) * s_in * sq[:3]
        in_box = rng.uniform(-1, 1, (20000, 3)) * inner
        assert inside_outside(sq, in_ell).max() < 1.0
        assert inside_outside(sq, in_box).max() < 1.0
        # the cones hold the surface (the rim test's own table, tested with interior points there)
        x, y, z = surf.T
        tau = np.where(z >= 0.0, cone[3], cone[4])
        assert (x**2 * cone[0] + y**2 * cone[1] - cone[2] * (1.0 + tau * z) ** 2).max() <= 1e-9
