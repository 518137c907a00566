"""The tree-level matching likelihoods of eq. 5 (§3.4.3): the trained model the online matcher reads.

:class:`MatchingLikelihoods` holds the level-wise densities, priors and
thresholds that :func:`mvpose.train.matching_likelihoods.train_matching_likelihoods`
learns and :class:`mvpose.estimate.hierarchical_matching.HierarchicalMatcher`
evaluates; it lives in this layer so that ``estimate`` and ``train`` both
import it and neither imports the other for it.  ``to_arrays`` / ``from_arrays``
are the library file's ``matching`` part of the ``models`` section
(:mod:`mvpose.models.trained_models`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from mvpose.errors import ConfigError, LibraryError


@dataclass(frozen=True, eq=False)
class MatchingLikelihoods:
    """Level-wise likelihoods and priors of eq. 5 for an L-level tree (B bins of ``bin_width_px``).

    level1_pos, level1_neg : (B,) p(O_1 | s_1+), p(O_1 | s_1-) (1/px).
    trans_pp, trans_mp, trans_mm : (L-1, B, B) p(O_l | O_{l-1}, s+s+ / s-s+ / s-s-), l = 2 ... L,
        indexed [l-2, bin of O_{l-1}, bin of O_l].
    prior_level1 : p(s_1+).  p_plus_given_plus : (L,) p(s_l+ | s_{l-1}+) (entry 0 = p(s_1+)).
    tau_trained : (L,) level thresholds for the survival target.  counts : (L, 3) observations
        (s+ or s+s+, s- or s-s+, s-s-) per level.  survival_quantile : the target of ``tau_trained``.
    path_posterior : (P, L) the training paths' posteriors per level (kept so that :meth:`tau_for`
        can set another survival target at estimate time; empty in libraries trained before).
    """

    bin_width_px: float
    level1_pos: np.ndarray
    level1_neg: np.ndarray
    trans_pp: np.ndarray
    trans_mp: np.ndarray
    trans_mm: np.ndarray
    prior_level1: float
    p_plus_given_plus: np.ndarray
    tau_trained: np.ndarray
    counts: np.ndarray
    survival_quantile: float = 0.01
    path_posterior: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray) or f.name.startswith(("level1", "trans", "p_plus", "tau", "counts")):
                a = np.ascontiguousarray(v, dtype=np.float64)
                a.flags.writeable = False
                object.__setattr__(self, f.name, a)
            else:
                object.__setattr__(self, f.name, float(v))
        b = self.level1_pos.size
        L = self.n_levels
        if self.level1_neg.shape != (b,) or any(
            getattr(self, n).shape != (L - 1, b, b) for n in ("trans_pp", "trans_mp", "trans_mm")
        ):
            raise ValueError(f"MatchingLikelihoods: densities must be (B,) and (L-1, B, B) with B = {b}, L = {L}")
        if not 0.0 < self.prior_level1 < 1.0 or self.bin_width_px <= 0.0:
            raise ValueError("MatchingLikelihoods: prior_level1 must lie in (0, 1) and bin_width_px be > 0")

    @property
    def n_levels(self) -> int:
        return int(self.p_plus_given_plus.size)

    def tau_for(self, survival_quantile: float) -> np.ndarray:
        """(L,) level thresholds that let at least 1 - ``survival_quantile`` of the training paths survive.

        τ_l is the (``survival_quantile`` / L)-quantile of the training paths' posteriors at level l
        (union bound over the levels), as ``tau_trained`` is for the training target.
        """
        q = float(survival_quantile)
        if not 0.0 < q < 1.0:
            raise ConfigError(f"matching.survival_quantile must lie in (0, 1), got {q}")
        post = self.path_posterior
        if post.ndim != 2 or post.shape[0] == 0 or post.shape[1] != self.n_levels:
            raise LibraryError(
                "this library's matching model does not keep its training paths' posteriors (trained by an "
                "older mvpose), so matching.survival_quantile cannot set the thresholds; retrain it with "
                "`mvpose train`, or remove survival_quantile from the estimate config to use the trained tau"
            )
        return np.quantile(post, q / self.n_levels, axis=0, method="lower")

    @property
    def n_bins(self) -> int:
        return int(self.level1_pos.size)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for the library file's ``matching`` section; :meth:`from_arrays` inverts it."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = np.asarray(v, dtype=np.float64).reshape(-1) if np.ndim(v) == 0 else np.asarray(v)
        return out

    @classmethod
    def from_arrays(cls, arrays) -> MatchingLikelihoods:
        optional = ("path_posterior",)  # absent in libraries trained before it was kept
        missing = [f.name for f in fields(cls) if f.name not in arrays and f.name not in optional]
        if missing:
            raise ValueError(f"MatchingLikelihoods.from_arrays: missing arrays {missing}; retrain with `mvpose train`")
        kw = {}
        for f in fields(cls):
            if f.name not in arrays:
                continue
            a = np.asarray(arrays[f.name], dtype=np.float64)
            kw[f.name] = (
                float(a.reshape(-1)[0]) if f.name in ("bin_width_px", "prior_level1", "survival_quantile") else a
            )
        return cls(**kw)


__all__ = ["MatchingLikelihoods"]
