"""Global illumination changes of the simulated platform over time.

A slow drift (a sum of a few sinusoids with periods of tens of seconds: the
overall gain varies by up to ``drift_amplitude``, and the colour temperature
by up to ``colour_drift`` as a warm/cool tilt of red against blue) and a few
sudden changes (a light switching: the gain steps by 20–40 % at random
times, and back again at the next step).  The paper's sequences have such
lighting changes (Hofmann & Gavrila 2012, §4), which the background model
(§3.3) has to absorb.  Deterministic from the seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mvpose.config.schema import meta
from mvpose.errors import ConfigError


@dataclass(frozen=True)
class LightingConfig:
    """Lighting drift and steps (fractions of the nominal gain 1; times in s)."""

    seed: int = field(default=0, metadata=meta(min=0))
    drift: bool = True
    drift_amplitude: float = field(default=0.15, metadata=meta(min=0.0, max=0.5))
    colour_drift: float = field(default=0.03, metadata=meta(min=0.0, max=0.2))
    drift_period_s: tuple[float, float] = field(default=(20.0, 60.0), metadata=meta(unit="s", min=1.0, max=3600.0))
    n_steps: int = field(default=2, metadata=meta(min=0, max=50))
    step_size: tuple[float, float] = field(default=(0.2, 0.4), metadata=meta(min=0.0, max=0.9))
    #: Sign of the first step of each pair: "random" (70 % drops), "down" or "up".
    step_sign: str = field(default="random", metadata=meta(choices=("random", "down", "up")))


class LightingSchedule:
    """Per-channel gain g(t) (3,) of a sequence of ``duration_s`` seconds.

    g(t) = (1 + drift(t)) * (1 + colour(t) * (+1, 0, -1)) * level(t), where
    ``level`` is piecewise constant and changes only at ``step_times``.
    Bounds: each factor of the gain stays within ``gain_bounds``.
    """

    def __init__(self, config: LightingConfig, duration_s: float) -> None:
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ConfigError(f"lighting: duration_s must be > 0 seconds, got {duration_s}")
        self.config = config
        self.duration_s = float(duration_s)
        rng = np.random.default_rng([config.seed, 4401])
        lo, hi = sorted(config.drift_period_s)
        k = 3
        self._periods = rng.uniform(lo, hi, size=(2, k))
        self._phases = rng.uniform(0.0, 2.0 * np.pi, size=(2, k))
        w = rng.uniform(0.5, 1.0, size=(2, k))
        self._weights = w / w.sum(axis=1, keepdims=True)  # sum of |sin| terms <= 1
        n = config.n_steps
        times = np.sort(rng.uniform(0.05, 0.95, size=n) * self.duration_s)
        a, b = sorted(config.step_size)
        sizes = rng.uniform(a, b, size=n)
        signs = np.where(rng.uniform(size=n) < 0.7, -1.0, 1.0)
        if config.step_sign != "random":
            signs[:] = -1.0 if config.step_sign == "down" else 1.0
        levels = np.ones(n + 1)
        for i in range(n):  # alternate: a light switches (off or on), then back
            levels[i + 1] = 1.0 + signs[i] * sizes[i] if levels[i] == 1.0 else 1.0
        self.step_times = times
        self.levels = levels

    @property
    def gain_bounds(self) -> tuple[float, float]:
        """Lowest and highest value any channel of the gain can take."""
        c = self.config
        d = c.drift_amplitude if c.drift else 0.0
        e = c.colour_drift if c.drift else 0.0
        return (1 - d) * (1 - e) * self.levels.min(), (1 + d) * (1 + e) * self.levels.max()

    def level(self, time_s: float) -> float:
        """The switched light level (piecewise constant) at ``time_s``."""
        return float(self.levels[np.searchsorted(self.step_times, float(time_s), side="right")])

    def gain(self, time_s: float) -> np.ndarray:
        """RGB gain (3,) float64 at ``time_s`` (seconds)."""
        t = float(time_s)
        c = self.config
        g = np.full(3, self.level(t))
        if c.drift:
            s = np.sum(self._weights * np.sin(2.0 * np.pi * t / self._periods + self._phases), axis=1)
            g *= 1.0 + c.drift_amplitude * s[0]
            g *= 1.0 + c.colour_drift * s[1] * np.array([1.0, 0.0, -1.0])
        return g

    def apply(self, colour: np.ndarray, time_s: float) -> np.ndarray:
        """``colour`` (H, W, 3) times the gain at ``time_s``, clipped to [0, 1], float32."""
        out = np.multiply(colour, self.gain(time_s).astype(np.float32), dtype=np.float32)
        return np.clip(out, 0.0, 1.0, out=out)
