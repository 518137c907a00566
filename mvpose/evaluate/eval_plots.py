"""PNG plots of §4: pose error over time (Fig. 13's form) and best-of-top-K error vs K (Fig. 10's form).

* :func:`plot_pose_error_over_time`: the eq. 7 error (cm) per frame of one or
  more configurations, as labelled curves, over a grey image of the per-frame
  distribution of the errors of all hypotheses (lighter = denser, as in
  Fig. 13); frames without an estimate are marked under the axis.
* :func:`plot_best_of_top_k`: per verification stage (§3.6.1–3.6.3), the mean
  over frames of the smallest error among the K best-ranked hypotheses.

matplotlib is optional (``pip install mvpose[plots]``); it is imported when a
plot is drawn.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from mvpose.errors import MvposeError

#: Height of one bin of the error histograms behind Fig. 13 (cm).
HISTOGRAM_BIN_CM = 1.0
_STAGE_LABELS = {
    "exemplar_verification": "exemplar verification (§3.6.1)",
    "rendering_verification": "rendering verification (§3.6.2)",
    "optimisation": "local optimisation (§3.6.3)",
}


def require_matplotlib():
    """matplotlib's pyplot on the Agg backend; :class:`MvposeError` naming ``pip install mvpose[plots]`` if absent."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise MvposeError(
            "writing the evaluation plots needs matplotlib: pip install mvpose[plots] (or leave the plots out)"
        ) from exc
    return plt


def error_histogram_image(frames, hypothesis_errors: Mapping[int, np.ndarray], bin_edges_cm) -> np.ndarray:
    """(n_bins, len(frames)) per-frame densities of the hypotheses' errors (cm), each column summing to 1.

    Column j is the histogram over ``bin_edges_cm`` of ``hypothesis_errors[frames[j]]``
    (errors beyond the last edge go into the last bin); a frame without
    hypotheses is a zero column.
    """
    edges = np.asarray(bin_edges_cm, dtype=np.float64)
    frames = np.asarray(frames, dtype=np.int64)
    image = np.zeros((edges.size - 1, frames.size))
    for j, f in enumerate(frames):
        e = np.asarray(hypothesis_errors.get(int(f), ()), dtype=np.float64)
        e = e[np.isfinite(e)]
        if e.size == 0:
            continue
        counts, _ = np.histogram(np.clip(e, edges[0], edges[-1]), bins=edges)
        image[:, j] = counts / e.size
    return image


def plot_pose_error_over_time(
    path: str | Path,
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]],
    hypothesis_errors: Mapping[int, np.ndarray] | None = None,
    *,
    title: str = "",
    background_label: str = "",
    correct_cm: float = 10.0,
    ylabel: str = "pose error, eq. 7 (cm)",
) -> Path:
    """Fig. 13's form: eq. 7 error (cm) vs frame per configuration, over the hypotheses' error histograms.

    ``curves`` maps a configuration label to (frames, errors in cm, NaN where
    the frame has no estimate).  ``hypothesis_errors`` maps a frame to the
    errors of its hypotheses (:func:`mvpose.evaluate.pose_errors.hypothesis_errors_cm`);
    ``background_label`` names where they come from in the legend;
    ``ylabel`` names the error (which joints were scored).
    """
    plt = require_matplotlib()
    path = Path(path)
    all_frames = np.concatenate([np.asarray(f, np.int64) for f, _ in curves.values()] + [np.zeros(0, np.int64)])
    if hypothesis_errors:
        all_frames = np.concatenate([all_frames, np.fromiter(hypothesis_errors, np.int64)])
    if all_frames.size == 0:
        raise MvposeError(f"{path.name}: nothing to plot (no frames with an error)")
    lo, hi = int(all_frames.min()), int(all_frames.max())
    values = [np.asarray(e, np.float64) for _, e in curves.values()]
    if hypothesis_errors:
        values.append(np.percentile(np.concatenate(list(hypothesis_errors.values())), 99.0, keepdims=True))
    finite = np.concatenate([v[np.isfinite(v)] for v in values] + [np.zeros(1)])
    top = max(2.0 * correct_cm, float(np.ceil(finite.max() * 1.1 / 5.0) * 5.0))

    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    if hypothesis_errors:
        edges = np.arange(0.0, top + HISTOGRAM_BIN_CM, HISTOGRAM_BIN_CM)
        frames = np.arange(lo, hi + 1)
        image = error_histogram_image(frames, hypothesis_errors, edges)
        # A square root lifts sparse bins so that a small cluster of hypotheses is still visible.
        ax.imshow(
            np.sqrt(image),
            origin="lower",
            aspect="auto",
            cmap="gray",
            extent=(lo - 0.5, hi + 0.5, edges[0], edges[-1]),
            interpolation="nearest",
        )
        label = "hypotheses per frame" + (f" ({background_label})" if background_label else "")
        ax.plot([], [], color="0.75", lw=6, label=label)
    ax.axhline(correct_cm, color="tab:red", lw=0.9, ls="--", alpha=0.8, label=f"{correct_cm:g} cm")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (name, (frames, errors)) in enumerate(curves.items()):
        frames = np.asarray(frames, np.int64)
        errors = np.asarray(errors, np.float64)
        colour = colours[i % len(colours)]
        n_missing = int(np.count_nonzero(~np.isfinite(errors)))
        label = name + (f" ({n_missing} frames without estimate)" if n_missing else "")
        ax.plot(frames, errors, color=colour, lw=1.6, marker="." if frames.size < 60 else None, label=label)
        if n_missing:
            gap = frames[~np.isfinite(errors)]
            ax.plot(gap, np.full(gap.size, 0.02 * top * (i + 1)), "|", color=colour, ms=12, mew=2)
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_xlim(lo - 0.5, hi + 0.5)
    ax.set_ylim(0.0, top)
    ax.set_xlabel("frame")
    ax.set_ylabel(ylabel)
    ax.set_title(title or "Pose error over time")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.85)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_best_of_top_k(
    path: str | Path,
    curves: Mapping[str, Mapping[int, float]],
    *,
    n_frames: Mapping[str, int] | None = None,
    title: str = "",
    ylabel: str = "best pose error among top K, eq. 7 (cm)",
) -> Path:
    """Fig. 10's form: mean over frames of the smallest eq. 7 error (cm) among the top K, vs K, per stage.

    ``ylabel`` names the error (which joints were scored).
    """
    plt = require_matplotlib()
    path = Path(path)
    if not any(curves.values()):
        raise MvposeError(f"{path.name}: no verification stage with hypotheses to plot")
    fig, ax = plt.subplots(figsize=(6.5, 4.5), constrained_layout=True)
    for stage, per_k in curves.items():
        if not per_k:
            continue
        ks = np.array(sorted(per_k), dtype=np.int64)
        label = _STAGE_LABELS.get(stage, stage)
        if n_frames and stage in n_frames:
            label += f", {n_frames[stage]} frames"
        ax.plot(ks, [per_k[int(k)] for k in ks], marker="." if ks.size < 30 else None, label=label)
    ax.set_xlabel("K (best-ranked hypotheses)")
    ax.set_ylabel(ylabel)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, color="0.9")
    ax.set_title(title or "Best of the top K after each verification stage")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
