"""PNG plots of the trained models, for a person to check them (cf. Fig. 5 of the paper).

* ``selection_pdfs.png``: p(O|s⁺) and p(O|s⁻) of three first-level ancestors of
  different saliency (lowest, median and highest mean of O⁻), each fitted PDF
  over the histogram of its training observations (eq. 6, §3.5);
* ``matching_likelihoods.png``: per tree level, the densities of the
  uni-directional chamfer observation for correct and incorrect matches
  (eq. 5; levels > 1 marginalised over the parent observation with the
  training counts), with τ_l in the titles;
* ``transition_model.png``: :func:`mvpose.train.transition_plot.plot_transition_model`.

matplotlib is optional (``pip install mvpose[plots]``); it is imported inside
:func:`write_plots` only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose.errors import MvposeError
from mvpose.models.selection_pdfs import _FAMILY_NAMES, _pdf


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise MvposeError("writing plots needs matplotlib: pip install mvpose[plots]") from exc
    return plt


def salient_ancestors(selection, obs, k: int = 3) -> list[int]:
    """Up to ``k`` first-level ancestors with their own s⁻ fit: lowest, median and highest mean O⁻."""
    own = np.flatnonzero(np.asarray(selection.counts) > 0)
    if own.size == 0:
        return []
    means = np.array([obs.negative[obs.negative_ancestor == a].mean() for a in own])
    order = own[np.argsort(means, kind="stable")]
    pick = np.unique(np.linspace(0, order.size - 1, min(k, order.size)).round().astype(int))
    return [int(order[i]) for i in pick]


def plot_selection_pdfs(selection, obs, path: str | Path) -> Path:
    """Fig. 5 style: the fitted p(O|s⁺) and p(O|s⁻) over their histograms (O in px)."""
    plt = _pyplot()
    path = Path(path)
    hi = float(np.percentile(np.concatenate([obs.positive, obs.negative]), 99.5)) * 1.1 + 1e-6
    x = np.linspace(0.0, hi, 400)
    bins = np.linspace(0.0, hi, 41)
    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    f, p0, p1 = selection.positive
    ax.hist(obs.positive, bins=bins, density=True, color="tab:green", alpha=0.35, label=f"s⁺ ({obs.positive.size})")
    ax.plot(x, _pdf(int(f), p0, p1, x), color="tab:green", lw=2, label=f"p(O|s⁺) {_FAMILY_NAMES[int(f)]}")
    colours = ("tab:red", "tab:orange", "tab:purple")
    for c, a in zip(colours, salient_ancestors(selection, obs), strict=False):
        o = obs.negative[obs.negative_ancestor == a]
        fa, q0, q1 = selection.negative[a]
        ax.hist(o, bins=bins, density=True, color=c, alpha=0.25, label=f"s⁻, ancestor {a} ({o.size})")
        ax.plot(x, _pdf(int(fa), q0, q1, x), color=c, lw=2, label=f"p(O|s⁻, {a}) {_FAMILY_NAMES[int(fa)]}")
    ax.set_xlabel("bi-directional chamfer distance O (px, library scale)")
    ax.set_ylabel("density (1/px)")
    ax.set_title("pose-selection PDFs (eq. 6)")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _level_marginals(lk) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per level, (p(O|correct), p(O|incorrect)) densities over the bins."""
    out = [(lk.level1_pos, lk.level1_neg)]
    w = lk.bin_width_px
    for level in range(1, lk.n_levels):
        # parent observation weights: the level-above correct/incorrect densities as bin probabilities
        wp = out[-1][0] * w
        wn = out[-1][1] * w
        out.append((wp @ lk.trans_pp[level - 1], wn @ lk.trans_mp[level - 1]))
    return out


def plot_matching_likelihoods(lk, path: str | Path) -> Path:
    """Per tree level: densities of the uni-directional chamfer O_l for correct and incorrect matches."""
    plt = _pyplot()
    path = Path(path)
    L = lk.n_levels
    x = (np.arange(lk.n_bins) + 0.5) * lk.bin_width_px
    fig, axes = plt.subplots(1, L, figsize=(4.5 * L, 3.8), constrained_layout=True, squeeze=False)
    for level, (pos, neg) in enumerate(_level_marginals(lk), start=1):
        ax = axes[0, level - 1]
        ax.plot(x, pos, "g-", label="correct (s⁺)")
        ax.plot(x, neg, "r-", label="incorrect (s⁻)")
        n = lk.counts[level - 1]
        ax.set_title(f"level {level}: τ = {lk.tau_trained[level - 1]:.2g}, n = {int(n[0])}/{int(n[1] + n[2])}",
                     fontsize=9)  # fmt: skip
        ax.set_xlabel("O_l (px)")
        ax.set_ylabel("density (1/px)")
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def write_plots(models, selection_obs, out_dir: str | Path) -> list[Path]:
    """Write the three PNGs into ``out_dir`` (created); returns their paths."""
    from mvpose.train.transition_plot import plot_transition_model

    _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        plot_selection_pdfs(models.selection, selection_obs, out / "selection_pdfs.png"),
        plot_matching_likelihoods(models.matching, out / "matching_likelihoods.png"),
        plot_transition_model(models.transition, out / "transition_model.png"),
    ]


__all__ = ["plot_matching_likelihoods", "plot_selection_pdfs", "salient_ancestors", "write_plots"]
