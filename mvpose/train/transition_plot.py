"""PNG plot of a fitted transition model (eq. 17): densities over their training histograms (cf. Fig. 5).

matplotlib is imported inside :func:`plot_transition_model` only; it is not
a dependency of mvpose.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose.errors import MvposeError
from mvpose.models.transition_model import (
    CONDITIONAL_KEYPOINTS,
    CONDITIONAL_NAMES,
    COUNT_NAMES,
    MARGINAL_KEYPOINTS,
    MARGINAL_NAMES,
    TransitionModel,
    _count_col,
)


def plot_transition_model(model: TransitionModel, path: str | Path) -> Path:
    """Write a PNG: top row, each marginal p(u) (u = log d, density in log space) over the histogram of
    the training displacements; bottom row, each conditional log p(u_child | u_parent) as an image."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise MvposeError("plotting the transition model needs matplotlib: pip install matplotlib") from exc
    path = Path(path)
    nodes = model.nodes
    d_cm = np.exp(nodes) * 100.0
    fig, axes = plt.subplots(2, 4, figsize=(16, 7), constrained_layout=True)
    for i, (name, kp) in enumerate(zip(MARGINAL_NAMES, MARGINAL_KEYPOINTS, strict=True)):
        ax = axes[0, i]
        counts = model.counts[_count_col(kp)].astype(np.float64)
        hist = counts / max(counts.sum() * model.du, 1e-300)
        ax.bar(d_cm, hist, width=d_cm * (np.exp(model.du) - 1.0), color="0.75", label="training histogram")
        # density in u = log d: p(u) = p(d) d
        ax.plot(d_cm, np.exp(model.marginal_log_pdf[i] + nodes), "r-", label=f"fit ({model.marginal_family[i]})")
        ax.set_xscale("log")
        ax.set_xlabel(f"d_{name} per frame (cm, {model.frame_rate:g} fps)")
        ax.set_ylabel("density of log d")
        ax.legend(fontsize=8)
    ax = axes[0, 3]
    for j, name in enumerate(COUNT_NAMES):
        counts = model.counts[j].astype(np.float64)
        ax.plot(d_cm, counts / max(counts.sum() * model.du, 1e-300), label=name)
    ax.set_xscale("log")
    ax.set_xlabel("d per frame (cm)")
    ax.set_title(f"histograms ({model.n_pairs} pairs, {model.n_frames} frames)", fontsize=9)
    ax.legend(fontsize=7)
    keep = model.counts.sum(axis=0) > 0
    lo, hi = np.flatnonzero(keep)[[0, -1]] if keep.any() else (0, nodes.size - 1)
    extent = (d_cm[lo], d_cm[hi], d_cm[lo], d_cm[hi])
    for i, (name, (kp_p, kp_c)) in enumerate(zip(CONDITIONAL_NAMES, CONDITIONAL_KEYPOINTS, strict=True)):
        ax = axes[1, i]
        q = np.log10(np.exp(model.conditional_log_pdf[i] + nodes[None, :]))[lo : hi + 1, lo : hi + 1]
        ax.imshow(q.T, origin="lower", aspect="auto", extent=np.log10(extent), cmap="viridis", vmin=q.max() - 4)
        ax.set_xlabel(f"log10 d_{COUNT_NAMES[_count_col(kp_p)]} (cm)")
        ax.set_ylabel(f"log10 d_{COUNT_NAMES[_count_col(kp_c)]} (cm)")
        ax.set_title(f"log10 p(log d | parent): {name}", fontsize=9)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
