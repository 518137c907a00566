"""Lighting schedule: continuity except at the declared steps, bounds, determinism."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mvpose.errors import ConfigError
from mvpose.simulate.lighting import LightingConfig, LightingSchedule


def _gains(sched, times):
    return np.array([sched.gain(t) for t in times])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gain_is_continuous_except_at_step_times(seed):
    cfg = LightingConfig(seed=seed, n_steps=3)
    sched = LightingSchedule(cfg, 60.0)
    dt = 0.01
    times = np.arange(0.0, 60.0, dt)
    g = _gains(sched, times)
    jumps = np.abs(np.diff(g, axis=0)).max(axis=1)
    # drift slope bound: amplitude * 2 pi / shortest period (plus the colour term)
    slope = (cfg.drift_amplitude + cfg.colour_drift) * 2 * np.pi / cfg.drift_period_s[0] * 1.5
    has_step = np.array(
        [np.any((sched.step_times > a) & (sched.step_times <= b)) for a, b in itertools.pairwise(times)]
    )
    assert has_step.sum() == 3
    assert np.all(jumps[~has_step] < slope * dt)
    assert np.all(jumps[has_step] > 0.2 * 0.8)  # a 20-40 % switch, scaled by the drift
    assert np.all(jumps[has_step] < 0.4 * 1.2)


def test_gain_stays_within_bounds_and_drifts_about_15_percent():
    sched = LightingSchedule(LightingConfig(seed=4, n_steps=0), 300.0)
    g = _gains(sched, np.linspace(0.0, 300.0, 3001))
    lo, hi = sched.gain_bounds
    assert lo == pytest.approx(0.85 * 0.97) and hi == pytest.approx(1.15 * 1.03)
    assert np.all((g >= lo) & (g <= hi))
    assert g.max() - g.min() > 0.1  # it does drift
    assert np.ptp(g[:, 0] - g[:, 2]) > 0.01  # and the colour temperature too


def test_deterministic_and_switchable():
    a = LightingSchedule(LightingConfig(seed=9), 20.0)
    b = LightingSchedule(LightingConfig(seed=9), 20.0)
    t = np.linspace(0, 20, 57)
    assert np.array_equal(_gains(a, t), _gains(b, t))
    assert np.array_equal(a.step_times, b.step_times)
    flat = LightingSchedule(LightingConfig(drift=False, n_steps=0), 20.0)
    assert np.array_equal(_gains(flat, t), np.ones((len(t), 3)))


def test_apply_multiplies_and_clips():
    sched = LightingSchedule(LightingConfig(seed=1), 10.0)
    img = np.full((4, 5, 3), 0.5, dtype=np.float32)
    img[0, 0] = 1.0
    out = sched.apply(img, 3.0)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out[1, 1], 0.5 * sched.gain(3.0), rtol=1e-6)
    assert out.max() <= 1.0


def test_bad_duration():
    with pytest.raises(ConfigError, match="duration_s"):
        LightingSchedule(LightingConfig(), -1.0)
