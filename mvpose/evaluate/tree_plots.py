"""Fig. 9 (§4.1) as one PNG: correct pose hypotheses vs top-ranked 2D exemplars for two trees, and their ratio.

(a) the mean number of correct 3D poses (eq. 7 < threshold) among the poses of the N best-ranked leaf exemplars,
per tree, log–log (a curve stops where a tree has no correct pose: a log axis has no zero);
(b) the ratio of (a) between the trees (the first tree over the second), and the same ratio normalised by the
number of extracted poses of either tree (i.e. the ratio of the fractions correct).  Input:
:class:`mvpose.evaluate.tree_comparison.TreeComparison`.  matplotlib is imported when the plot is drawn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose.evaluate.eval_plots import require_matplotlib

_LABELS = {"hybrid": "hybrid tree (appearance, Fig. 4)", "kmeans": "k-means tree (joint angles)"}


def _positive(a) -> np.ndarray:
    """Values for a log axis: non-positive and non-finite become NaN (gaps in the curve)."""
    a = np.asarray(a, dtype=np.float64)
    return np.where(np.isfinite(a) & (a > 0), a, np.nan)


def plot_tree_comparison(result, path: str | Path, *, threshold: int = 0, title: str = "") -> Path:
    """Write Fig. 9 (a) and (b) side by side to ``path`` (PNG) for ``result.thresholds_cm[threshold]``."""
    plt = require_matplotlib()
    path = Path(path)
    n = np.asarray(result.top_n, dtype=np.float64)
    th = float(result.thresholds_cm[threshold])
    correct = result.correct(threshold)
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11.0, 4.2))
    markers = ("o", "s", "^", "D")
    for ti, name in enumerate(result.trees):
        ax_a.plot(n, _positive(correct[ti]), marker=markers[ti % 4], ms=4, label=_LABELS.get(name, name))
    ax_a.set_xscale("log")
    ax_a.set_xlim(n.min() / 1.3, n.max() * 1.3)  # explicit: an all-NaN curve gives no data limits
    if np.isfinite(_positive(correct)).any():  # a log axis of no positive value would warn and show nothing
        ax_a.set_yscale("log")
    ax_a.set_xlabel("number of top-ranked 2D pose exemplars N")
    ax_a.set_ylabel(f"correct 3D poses (eq. 7 < {th:g} cm)")
    ax_a.set_title("(a) correct pose hypotheses")
    ax_a.grid(True, which="both", alpha=0.3)
    ax_a.legend(fontsize=8)

    first, second = result.trees[0], result.trees[1]
    ax_b.plot(n, result.ratio(threshold), marker="o", ms=4, label=f"correct poses, {first} / {second}")
    ax_b.plot(n, result.normalised_ratio(threshold), marker="s", ms=4, ls="--", label="normalised by extracted poses")
    ax_b.axhline(1.0, color="grey", lw=0.8)
    if not np.isfinite(result.ratio(threshold)).any():
        ax_b.text(0.5, 0.5, f"no correct pose in the {second} tree: ratio undefined", ha="center",
                  transform=ax_b.transAxes)  # fmt: skip
    ax_b.set_xscale("log")
    ax_b.set_xlim(n.min() / 1.3, n.max() * 1.3)
    ax_b.set_xlabel("number of top-ranked 2D pose exemplars N")
    ax_b.set_ylabel("ratio")
    ax_b.set_title(f"(b) ratio {first} / {second}")
    ax_b.set_ylim(bottom=0.0)
    ax_b.grid(True, which="both", alpha=0.3)
    ax_b.legend(fontsize=8)
    fig.suptitle(title or f"Fig. 9: tree comparison, mean over {result.n_views} views (frame × camera)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
