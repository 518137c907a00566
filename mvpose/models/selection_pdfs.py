"""Pose-selection PDFs of eq. 6 (§3.5): p(O | s⁺) and p(O | s⁻) of the bi-directional chamfer distance O.

p(O | s⁺) is aggregated over all correct exemplars and fitted by a log-normal;
p(O | s⁻) is kept per first-level ancestor of the exemplar (|S_1|
distributions, for the saliency of exemplars) and fitted by both a log-normal
and a normal, keeping the class with the lowest mean squared error against
the histogram, as the paper does.  Ancestors with too few observations fall
back to the pooled s⁻ fit.  The fitted PDFs give the posterior of eq. 6:

    p(π | O) = p(O|s⁺) / (p(O|s⁺) |Π_s| + p(O|s⁻) |Π \\ Π_s|).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from mvpose.errors import MvposeError

LOGNORMAL, NORMAL = 0, 1
_FAMILY_NAMES = ("lognormal", "normal")


def _hist(obs: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray]:
    hi = float(np.percentile(obs, 99.5)) * 1.2 + 1e-9
    density, edges = np.histogram(obs, bins=bins, range=(0.0, hi), density=True)
    return 0.5 * (edges[:-1] + edges[1:]), density


def _pdf(family: int, p0: float, p1: float, x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if family == LOGNORMAL:
        xs = np.maximum(x, 1e-12)
        return np.where(x > 0, np.exp(-((np.log(xs) - p0) ** 2) / (2 * p1**2)) / (xs * p1 * np.sqrt(2 * np.pi)), 0.0)
    return np.exp(-((x - p0) ** 2) / (2 * p1**2)) / (p1 * np.sqrt(2 * np.pi))


def fit_family(obs, family: int) -> tuple[float, float]:
    """Maximum-likelihood parameters: (μ, σ) of log O for the log-normal, of O for the normal."""
    o = np.asarray(obs, dtype=np.float64)
    if family == LOGNORMAL:
        lo = np.log(np.maximum(o, 1e-6))
        return float(lo.mean()), float(max(lo.std(), 1e-3))
    return float(o.mean()), float(max(o.std(), 1e-6))


def fit_best(obs, bins: int = 40, families=(LOGNORMAL, NORMAL)) -> tuple[int, float, float, float]:
    """(family, p0, p1, mse): the family whose fit has the lowest mean squared error to the histogram."""
    o = np.asarray(obs, dtype=np.float64)
    centres, density = _hist(o, bins)
    best = None
    for fam in families:
        p0, p1 = fit_family(o, fam)
        mse = float(np.mean((_pdf(fam, p0, p1, centres) - density) ** 2))
        if best is None or mse < best[3]:
            best = (fam, p0, p1, mse)
    return best


@dataclass(frozen=True)
class SelectionPdfs:
    """Fitted PDFs of eq. 6.

    positive : (family, p0, p1) of p(O|s⁺).  negative : (|S_1|, 3) per
    first-level ancestor (family, p0, p1) of p(O|s⁻).  counts : (|S_1|,)
    observations behind each negative fit (0: the pooled fit was used).
    """

    positive: np.ndarray
    negative: np.ndarray
    counts: np.ndarray
    n_positive: int

    def log_pdf_positive(self, obs) -> np.ndarray:
        f, p0, p1 = self.positive
        return np.log(np.maximum(_pdf(int(f), p0, p1, obs), 1e-300))

    def log_pdf_negative(self, obs, ancestor) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        anc = np.broadcast_to(np.asarray(ancestor, dtype=np.int64), obs.shape).ravel()
        flat = obs.ravel()
        out = np.empty(flat.shape)
        # One stable sort by ancestor (a radix sort for small indices), then each ancestor's PDF on its slice:
        # the same arithmetic as one boolean mask per ancestor, without |S_1| passes over every observation.
        small = anc.astype(np.int16) if anc.size and 0 <= anc.min() and anc.max() < 1 << 15 else anc
        order = np.argsort(small, kind="stable")
        ranked = anc[order]
        cuts = np.flatnonzero(np.diff(ranked)) + 1
        for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, ranked.size], strict=True):
            if hi <= lo:
                continue
            idx = order[lo:hi]
            f, p0, p1 = self.negative[ranked[lo]]
            out[idx] = np.log(np.maximum(_pdf(int(f), p0, p1, flat[idx]), 1e-300))
        return out.reshape(obs.shape)

    def log_posterior(self, obs, ancestor, n_exemplar_poses, n_poses: int) -> np.ndarray:
        """log p(π | O) of eq. 6 for poses of exemplars with |Π_s| = n_exemplar_poses out of |Π| = n_poses."""
        lp = self.log_pdf_positive(obs)
        ln = self.log_pdf_negative(obs, ancestor)
        ns = np.asarray(n_exemplar_poses, dtype=np.float64)
        rest = np.maximum(float(n_poses) - ns, 0.0)
        # log(p+ / (p+ |Πs| + p- |Π\\Πs|)) computed stably.
        a = lp + np.log(np.maximum(ns, 1e-300))
        b = ln + np.log(np.maximum(rest, 1e-300))
        return lp - np.logaddexp(a, b)

    def to_arrays(self) -> dict[str, np.ndarray]:
        meta = {"families": list(_FAMILY_NAMES), "n_positive": int(self.n_positive)}
        return {
            "positive": np.asarray(self.positive, np.float64),
            "negative": np.asarray(self.negative, np.float64),
            "counts": np.asarray(self.counts, np.int64),
            "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8).copy(),
        }

    @classmethod
    def from_arrays(cls, arrays) -> SelectionPdfs:
        try:
            meta = json.loads(bytes(np.asarray(arrays["meta"], dtype=np.uint8)).decode())
            pos = np.asarray(arrays["positive"], np.float64)
            neg = np.asarray(arrays["negative"], np.float64)
            counts = np.asarray(arrays["counts"], np.int64)
        except (KeyError, ValueError) as exc:
            raise MvposeError(f"pose-selection PDFs are missing or malformed in the library ({exc}); retrain") from None
        if pos.shape != (3,) or neg.ndim != 2 or neg.shape[1] != 3 or counts.shape != (neg.shape[0],):
            raise MvposeError("pose-selection PDFs have inconsistent shapes in the library; retrain")
        return cls(pos, neg, counts, int(meta["n_positive"]))

    @classmethod
    def fit(
        cls, positive_obs, negative_obs, negative_ancestor, n_first_level: int, min_count: int = 50, bins: int = 40
    ) -> SelectionPdfs:
        """Fit from observations: bi-directional chamfer distances of correct exemplars, and of incorrect ones
        with the first-level ancestor (0 … n_first_level−1) of each incorrect exemplar."""
        pos = np.asarray(positive_obs, dtype=np.float64).ravel()
        neg = np.asarray(negative_obs, dtype=np.float64).ravel()
        anc = np.asarray(negative_ancestor, dtype=np.int64).ravel()
        if pos.size < 10 or neg.size < 10:
            raise MvposeError(
                f"too few training observations for the pose-selection PDFs ({pos.size} correct, {neg.size} "
                "incorrect); train on more labelled frames"
            )
        if anc.shape != neg.shape or (anc.size and (anc.min() < 0 or anc.max() >= n_first_level)):
            raise MvposeError("negative_ancestor must give a first-level node index (0 … |S_1|-1) per observation")
        positive = np.array([LOGNORMAL, *fit_family(pos, LOGNORMAL)])
        pooled = fit_best(neg, bins)[:3]
        negative = np.empty((n_first_level, 3))
        counts = np.zeros(n_first_level, np.int64)
        for a in range(n_first_level):
            o = neg[anc == a]
            if o.size >= min_count:
                negative[a] = fit_best(o, bins)[:3]
                counts[a] = o.size
            else:
                negative[a] = pooled
        return cls(positive, negative, counts, int(pos.size))
