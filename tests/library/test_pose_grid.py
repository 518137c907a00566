"""Tests of mvpose.library.pose_grid (§3.4.1, Appendix A.3: Table 5, inequalities 21, collisions)."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from mvpose.body.body_model import load_body_model
from mvpose.body.collision import collision_samples, parts_collide
from mvpose.body.kinematics import forward_kinematics
from mvpose.errors import LibraryError
from mvpose.library.library_config import AngleRange, PoseGridConfig, load_library_config
from mvpose.library.pose_grid import ANGLE_ROWS, PoseGrid, angle_values, collision_pairs, inequalities_21

PRESETS = Path(__file__).resolve().parents[2] / "configs" / "library"


@pytest.fixture(scope="module")
def body():
    return load_body_model()


def _small_config(**kw) -> PoseGridConfig:
    """Every row varied (head too, so the arm-head split is exercised), a few values each."""
    base = PoseGridConfig(
        phi_t=AngleRange(75.0, 90.0, 2),
        theta_t=AngleRange(80.0, 100.0, 2),
        psi_t=AngleRange(-180.0, 90.0, 4),
        phi_h=AngleRange(-30.0, 0.0, 2),
        psi_h=AngleRange(-30.0, 30.0, 3),
        phi_s=AngleRange(-45.0, 144.0, 4),
        theta_s=AngleRange(15.0, 148.0, 4),
        psi_s=AngleRange(-80.0, 100.0, 5),
        theta_e=AngleRange(0.0, 140.0, 3),
    )
    return dataclasses.replace(base, **kw)


@pytest.fixture(scope="module")
def small(body):
    return PoseGrid.build(_small_config(), body)


@pytest.fixture(scope="module")
def small_dedup(body):
    return PoseGrid.build(_small_config(dedup_straight_twist=True), body)


def test_value_tables_match_table5(body):
    cfg = PoseGridConfig()
    tables = [angle_values(getattr(cfg, name)) for name in ANGLE_ROWS]
    expect = {
        "phi_t": [75, 82.5, 90],
        "theta_t": [80, 90, 100],
        "psi_t": -180 + 22.5 * np.arange(16),
        "phi_h": [-30, 0],
        "psi_h": [-30, 0, 30],
        "phi_s": -45 + 27 * np.arange(8),
        "theta_s": 15 + 19 * np.arange(8),
        "psi_s": -80 + 22.5 * np.arange(9),
        "theta_e": 28 * np.arange(6),
    }
    for name, v in zip(ANGLE_ROWS, tables, strict=True):
        assert_allclose(np.degrees(v), expect[name], atol=1e-9, err_msg=name)
    # the neutral reading keeps one value of the torso-lean and head rows
    cfg = _small_config(reading="neutral_torso_head", collisions=False, theta_t=AngleRange(80.0, 100.0, 3))
    g = PoseGrid.build(cfg, body)
    assert_allclose(np.degrees([g.values[k][0] for k in (0, 1, 3, 4)]), [90, 90, 0, 0], atol=1e-9)
    assert [v.size for v in g.values[:5]] == [1, 1, 4, 1, 1]
    # the neutral-head reading keeps the torso lean rows whole
    cfg = _small_config(reading="neutral_head", collisions=False, theta_t=AngleRange(80.0, 100.0, 3))
    g = PoseGrid.build(cfg, body)
    assert_allclose(np.degrees([g.values[k][0] for k in (3, 4)]), [0, 0], atol=1e-9)
    assert_allclose(np.degrees(g.values[1]), [80, 90, 100], atol=1e-9)
    assert [v.size for v in g.values[:5]] == [cfg.phi_t.steps, 3, 4, 1, 1]


def test_inequalities_match_brute_force_loop(body):
    one = AngleRange(0.0, 0.0, 1)
    cfg = dataclasses.replace(
        PoseGridConfig(), collisions=False, phi_t=one, theta_t=one, psi_t=one, phi_h=one, psi_h=one
    )
    g = PoseGrid.build(cfg, body)
    kept = set()
    for i, j, k, m in itertools.product(range(8), range(8), range(9), range(6)):
        phi, theta, psi, te = -45 + 27 * i, 15 + 19 * j, -80 + 22.5 * k, 28 * m
        ok = theta <= 1.5 * te + 310
        if psi > 40 and theta > -0.5 * psi + 110:
            ok = False
        if phi < 3 * psi - 160:
            ok = False
        if ok:
            kept.add((i, j, k, m))
    assert len(kept) == 2520  # 2 520 of 3 456 arm combos pass eq. 21
    assert {tuple(int(x) for x in row) for row in g.arm_codes} == kept
    assert g.stats["arm_after_21"] == 2520
    assert not inequalities_21(0.0, 100.0, 60.0, 0.0)  # θs > -0.5 ψs + 110 with ψs > 40
    assert not inequalities_21(-45.0, 15.0, 100.0, 0.0)  # φs < 3 ψs - 160


def test_collision_decomposition_equals_full_body_test(body, small):
    """20k random poses of the (21)-filtered product: allowed iff the full-body parts_collide says no."""
    rng = np.random.default_rng(3)
    n = 20_000
    th = rng.integers(0, small.n_torso * small.n_head, n)
    lr = rng.integers(0, small.n_arm, (n, 2))
    codes = np.column_stack([th, lr]).astype(np.uint16)
    got = small.index_of(codes) >= 0
    # decode the product pose directly from the value tables
    t, h = np.divmod(th, small.n_head)
    v = small.values
    i0, rest = np.divmod(t, v[1].size * v[2].size)
    i1, i2 = np.divmod(rest, v[2].size)
    j0, j1 = np.divmod(h, v[4].size)
    arm = small.arm_angles()
    poses = np.column_stack([v[0][i0], v[1][i1], v[2][i2], v[3][j0], v[4][j1], arm[lr[:, 0]], arm[lr[:, 1]]])
    roots = rng.uniform([-2, -2, 0.9], [2, 2, 1.4], (n, 3))
    tr = forward_kinematics(body, poses, roots).part_transforms
    cfg = small.config
    samples = collision_samples(body.sq_params, spacing=cfg.collision_spacing_m)
    collide = parts_collide(body.sq_params, tr, collision_pairs(), samples, margin=cfg.collision_margin)
    assert 0.2 < collide.mean() < 0.8  # both allowed and rejected poses are tested
    assert_array_equal(got, ~collide)


def test_pair_set_excludes_parent_child_and_neck_head():
    pairs = {tuple(p) for p in collision_pairs().tolist()}
    for excluded in [(0, 1), (0, 2), (1, 2), (0, 3), (3, 4), (4, 5), (0, 6), (6, 7), (7, 8)]:
        assert excluded not in pairs
    for included in [(0, 4), (0, 5), (2, 5), (3, 5), (3, 6), (5, 8)]:
        assert included in pairs


def test_decode_encode_round_trip(small, small_dedup):
    rng = np.random.default_rng(5)
    for g in (small, small_dedup):
        idx = rng.integers(0, g.n_poses, 3000)
        assert_array_equal(g.index_of(g.codes(idx)), idx)
        poses = g.poses(idx)
        assert_array_equal(g.encode_poses(poses), idx)
        assert_array_equal(g.nearest(poses), idx)
    # a pose off the grid or a disallowed code is -1
    p = small.poses([0])
    p[0, 6] += 0.01
    assert small.encode_poses(p)[0] == -1
    assert small.n_pairs < small.n_head * small.n_arm**2  # some triples are rejected
    every = np.array([[th, l, r] for th in (0,) for l in range(small.n_arm) for r in range(small.n_arm)], np.uint16)
    assert (small.index_of(every) >= 0).sum() == small.head_offset[1]


def test_nearest_is_the_closest_grid_pose_brute_force(body):
    small = PoseGrid.build(_small_config(phi_t=AngleRange(75.0, 90.0, 2), theta_t=AngleRange(90.0, 90.0, 1)), body)
    rng = np.random.default_rng(11)
    allp = small.poses(np.arange(small.n_poses))
    lo = np.radians([70, 75, -180, -35, -35, -50, 10, -85, -5, -50, 10, -85, -5])
    hi = np.radians([95, 105, 180, 5, 35, 150, 150, 105, 145, 150, 150, 105, 145])
    queries = rng.uniform(lo, hi, (30, 13))
    got = small.nearest(queries)
    for q, g in zip(queries, got, strict=True):
        d = allp - q
        d[:, 2] = (d[:, 2] + np.pi) % (2 * np.pi) - np.pi
        dist = np.sum(d * d, axis=1)
        best = int(np.argmin(dist))
        assert dist[g] == pytest.approx(dist[best], abs=1e-12)
        assert g == best


@pytest.mark.parametrize("circular", [False, True])
def test_snap_kernel_equals_numpy_argmin(circular):
    """The nearest table value as numpy computes it (first minimum of |wrapped difference|), on random values,
    exact ties halfway between table values, and angles beyond ±π."""
    from mvpose.library import _pose_grid_kernels as gk

    table = np.radians(np.arange(-180.0, 180.0, 22.5))
    rng = np.random.default_rng(1)
    x = np.concatenate(
        [rng.uniform(-8.0, 8.0, 5000), table + np.radians(11.25), table - np.radians(11.25), table, [np.pi, -np.pi]]
    )
    d = x[:, None] - table[None, :]
    if circular:
        d = (d + np.pi) % (2 * np.pi) - np.pi
    want = np.argmin(np.abs(d), axis=1)
    got = np.empty(x.size, np.int64)
    gk.snap_kernel(table, x, circular, got)
    np.testing.assert_array_equal(got, want)


def test_python_mod_is_numpys_remainder_bit_for_bit():
    """The fmod-free modulo of the circular snap against numpy's remainder, on the edges of its fast paths."""
    from numba import njit

    from mvpose.library._pose_grid_kernels import python_mod

    @njit
    def apply(a, b, out):
        for i in range(a.size):
            out[i] = python_mod(a[i], b)

    b = 2.0 * np.pi
    rng = np.random.default_rng(4)
    special = [0.0, -0.0, b, -b, 2 * b, -2 * b, 5e-324, -5e-324, 1e-300, -1e-300, 1e20, -1e20, np.inf, -np.inf]
    near = [np.nextafter(v, t) for v in (b, -b, 2 * b, -2 * b) for t in (-np.inf, np.inf)]
    multiples = b * rng.integers(-3, 4, 2000) + rng.normal(0.0, 1e-15, 2000)
    a = np.concatenate([special, near, multiples, rng.uniform(-30.0, 30.0, 20000), rng.uniform(-1e-3, 1e-3, 2000)])
    got = np.empty_like(a)
    apply(a, b, got)
    with np.errstate(invalid="ignore"):
        want = np.remainder(a, b)
    assert np.isnan(got).tolist() == np.isnan(want).tolist()
    ok = ~np.isnan(want)
    np.testing.assert_array_equal(got[ok].view(np.int64), want[ok].view(np.int64))  # signs of zeros included


def test_nearest_with_hint_equals_the_search(small):
    """A hint whose head and arms equal the query's gives the searched nearest pose; other hints are ignored."""
    rng = np.random.default_rng(12)
    idx = rng.integers(0, small.n_poses, 400)
    turned = small.poses(idx)
    turned[:, 0:3] += rng.uniform(-0.6, 0.6, (400, 3))  # a torso turned to another camera, tilted off the grid
    queries = np.concatenate([turned, rng.uniform(-1.5, 1.5, (200, 13))])
    hint = np.concatenate([idx, rng.integers(-1, small.n_poses, 200)])
    want = small.nearest(queries)
    assert_array_equal(small.nearest(queries, hint=hint), want)
    assert_array_equal(want[:400] % small.n_pairs, idx % small.n_pairs)  # the hint's head and arms
    with pytest.raises(ValueError, match="one grid index per pose"):
        small.nearest(queries, hint=hint[:3])


def test_nearest_turned_is_nearest_per_column(small):
    """Each column of nearest_turned is nearest() of the poses with that column's ψt, hint or not."""
    rng = np.random.default_rng(13)
    idx = rng.integers(0, small.n_poses, 300)
    poses = np.concatenate([small.poses(idx), rng.uniform(-1.5, 1.5, (100, 13))])
    hint = np.concatenate([idx, rng.integers(-1, small.n_poses, 100)])
    psi = rng.uniform(-4.0, 4.0, (400, 3))  # beyond ±π too: the wrap
    for h in (None, hint):
        got = small.nearest_turned(poses, psi, hint=h)
        assert got.shape == (400, 3)
        for c in range(3):
            turned = poses.copy()
            turned[:, 2] = psi[:, c]
            assert_array_equal(got[:, c], small.nearest(turned, hint=h))
    with pytest.raises(ValueError, match=r"psi_t must be a finite \(400, C\)"):
        small.nearest_turned(poses, psi[:3])


def test_psi_t_shift_wraps(small):
    rng = np.random.default_rng(2)
    idx = rng.integers(0, small.n_poses, 500)
    n_ps = small.values[2].size
    step = 2 * np.pi / n_ps
    for k in (1, -1, 3, n_ps, -n_ps - 2):
        moved = small.with_psi_t_shift(idx, k)
        a, b = small.poses(idx), small.poses(moved)
        dpsi = (b[:, 2] - a[:, 2] - k * step + np.pi) % (2 * np.pi) - np.pi
        assert_allclose(dpsi, 0.0, atol=1e-9)
        assert_array_equal(np.delete(a, 2, axis=1), np.delete(b, 2, axis=1))
    assert_array_equal(small.with_psi_t_shift(idx, n_ps), idx)


def test_psi_t_shift_without_full_circle_gives_minus_one(body):
    g = PoseGrid.build(_small_config(psi_t=AngleRange(-90, 90, 3), collisions=False), body)
    assert not g.psi_t_wraps
    first = g.poses(np.arange(g.n_pairs))  # ψt index 0
    assert np.all(g.with_psi_t_shift(np.arange(g.n_pairs), -1) == -1)
    assert_allclose(g.poses(g.with_psi_t_shift(np.arange(g.n_pairs), 2))[:, 2], np.radians(90) + 0 * first[:, 2])


@pytest.mark.parametrize("factor", [2, 3])
def test_coarse_grid_is_a_subset(small_dedup, factor):
    c = small_dedup.coarse(factor)
    assert 0 < c.n_poses < small_dedup.n_poses
    assert np.all(small_dedup.encode_poses(c.poses(np.arange(c.n_poses))) >= 0)
    for k, (vc, vf) in enumerate(zip(c.values, small_dedup.values, strict=True)):
        assert np.isin(vc, vf).all()
        assert vc[0] == vf[0]
        if k != 2:  # ψt on the full circle has no end
            assert vc[-1] == vf[-1]
    # every straight (θe = 0) arm of the coarse value product is present
    assert (c.values[8][c.arm_codes[:, 3]] == 0).any()
    assert c.coarse_factor == factor
    assert_array_equal(small_dedup.coarse(1).pair_key, small_dedup.pair_key)


def test_dedup_keeps_one_twist_per_straight_arm(small, small_dedup):
    arm = np.degrees(small_dedup.arm_angles())
    straight = arm[arm[:, 3] == 0]
    assert len({(a, b) for a, b in straight[:, :2]}) == straight.shape[0]
    assert set(np.round(straight[:, 2], 6)) == {10.0}  # ψs table -80..100 in 5: 10° is nearest 0
    bent = small.arm_angles()[small.arm_angles()[:, 3] > 0]
    assert small_dedup.n_arm == bent.shape[0] + straight.shape[0]


def test_arrays_round_trip_and_corruption(small):
    arrays, meta = small.to_arrays()
    assert all(a.flags.c_contiguous for a in arrays.values())
    g = PoseGrid.from_arrays(arrays, meta)
    assert g.n_poses == small.n_poses
    idx = np.arange(0, small.n_poses, 97)
    assert_array_equal(g.poses(idx), small.poses(idx))
    assert g.config == small.config and g.body_fingerprint == small.body_fingerprint
    bad = dict(arrays)
    bad["head_offset"] = arrays["head_offset"][:-1]
    with pytest.raises(LibraryError, match="head_offset"):
        PoseGrid.from_arrays(bad, meta)
    with pytest.raises(LibraryError, match="pair_key"):
        PoseGrid.from_arrays({k: v for k, v in arrays.items() if k != "pair_key"}, meta)


def test_paper_grid_memory_under_one_gigabyte():
    """Upper bound without building it: one uint32 key per (head, left, right) triple after (21)."""
    cfg = PoseGridConfig()
    vals = [np.linspace(r.low, r.high, r.steps) for r in (cfg.phi_s, cfg.theta_s, cfg.psi_s, cfg.theta_e)]
    grid = np.array(list(itertools.product(*vals)))
    n_arm = int(inequalities_21(*grid.T).sum())
    n_head = cfg.phi_h.steps * cfg.psi_h.steps
    assert n_arm**2 < 2**32  # keys fit uint32
    bound = 4 * n_head * n_arm**2 + 8 * n_head * (n_arm + 1) + 8 * 3456
    assert bound < 0.2e9  # 152 MB before collisions (81 MB measured after them), far under 1 GB
    n_poses = cfg.phi_t.steps * cfg.theta_t.steps * cfg.psi_t.steps * n_head * n_arm**2
    assert n_poses == 5_486_745_600


@pytest.mark.parametrize("name", ["tiny", "standard", "paper"])
def test_presets_load(name):
    cfg = load_library_config(PRESETS / f"{name}.toml")
    assert cfg.name == name
    assert cfg.grid.reading == "neutral_torso_head" and cfg.grid.dedup_straight_twist


def test_tiny_preset_builds_a_few_thousand_poses(body):
    g = PoseGrid.build(load_library_config(PRESETS / "tiny.toml").grid, body)
    assert 1000 < g.n_poses < 20_000
    s = g.stats
    assert s["raw"] >= s["after_21"] >= s["after_dedup"] >= s["after_collisions"] == g.n_poses
    assert g.codes(np.arange(g.n_poses)).dtype == np.uint16


def test_invalid_inputs_raise(small, body):
    with pytest.raises(ValueError, match="pose indices"):
        small.poses([small.n_poses])
    with pytest.raises(ValueError, match="integers"):
        small.poses([0.5])
    with pytest.raises(ValueError, match=r"\(M, 13\)"):
        small.nearest(np.zeros((2, 12)))
    with pytest.raises(ValueError, match=r"\(M, 3\)"):
        small.index_of(np.zeros((2, 2), dtype=np.int64))
    with pytest.raises(ValueError, match="PoseGridConfig"):
        PoseGrid.build({}, body)
    with pytest.raises(ValueError, match="factor"):
        small.coarse(0)
