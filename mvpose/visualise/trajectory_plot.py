"""The 3D plot of the keypoint trajectories of a results folder (``trajectories.png`` of ``mvpose render``).

One line per keypoint of B (eq. 7) through the frames, in world metres with the up axis vertical and equal
scales on the three axes (a cube), so that lengths and heights read true.  Frames without an estimate
leave a gap in the lines.  The skeleton at the first and the last estimated frame is drawn in grey for
orientation.  matplotlib is optional (``pip install mvpose[plots]``); the figure is drawn on the Agg
canvas without pyplot's global state.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpose.visualise import RenderError
from mvpose.visualise.overlay import SKELETON_EDGES, skeleton_points

KEYPOINT_LABELS: tuple[str, ...] = (
    "torso centre",
    "head centre",
    "left shoulder",
    "left elbow",
    "left wrist",
    "right shoulder",
    "right elbow",
    "right wrist",
)
#: Line colours (matplotlib RGB): centre keypoints dark/gold, left blues, right oranges (as in the overlay).
KEYPOINT_COLOURS: tuple[str, ...] = (
    "#444444",
    "#d4a000",
    "#08519c",
    "#3182bd",
    "#6baed6",
    "#a63603",
    "#e6550d",
    "#fd8d3c",
)
_AXIS = {"X": 0, "Y": 1, "Z": 2}


def require_matplotlib():
    """matplotlib's ``Figure`` and Agg canvas classes; :class:`RenderError` naming the install when absent."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise RenderError(
            "the trajectory plot needs matplotlib: pip install mvpose[plots] (or leave the plot out)"
        ) from exc
    return Figure, FigureCanvasAgg


def _axes_order(up_axis: str) -> tuple[list[int], list[float], list[str]]:
    """World component, sign and label of the plot's (horizontal 1, horizontal 2, vertical) axes."""
    up = up_axis.strip().upper()
    up = up if up[:1] in "+-" else "+" + up
    if len(up) != 2 or up[1] not in _AXIS:
        raise RenderError(f"up_axis must be one of +X -X +Y -Y +Z -Z, got {up_axis!r}")
    k = _AXIS[up[1]]
    order = [(k + 1) % 3, (k + 2) % 3, k]  # cyclic, so the plot's axes stay right-handed
    sign = -1.0 if up[0] == "-" else 1.0
    signs = [sign, 1.0, sign]  # flipping up and one horizontal axis keeps the handedness
    labels = [("-" if s < 0 else "") + f"world {'xyz'[i]} (m)" for i, s in zip(order, signs, strict=True)]
    return order, signs, labels


def plot_keypoint_trajectories(
    path: str | Path,
    frames: np.ndarray,
    keypoints: np.ndarray,
    *,
    up_axis: str = "+Z",
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Write the 3D plot of ``keypoints`` (N, 8, 3; world m, NaN where a frame has no estimate) to ``path``.

    ``frames`` (N,) are the frame numbers of the rows (for the legend of the grey skeletons); ``up_axis``
    the world axis drawn vertically (``sequence.toml``'s convention, default +Z).  Returns ``path``.
    """
    Figure, FigureCanvasAgg = require_matplotlib()
    kp = np.asarray(keypoints, dtype=np.float64)
    frames = np.asarray(frames)
    if kp.ndim != 3 or kp.shape[1:] != (8, 3) or frames.shape != (len(kp),):
        raise RenderError(
            f"keypoints must be (N, 8, 3) with one frame number per row, got {kp.shape} and {frames.shape}"
        )
    order, signs, labels = _axes_order(up_axis)
    xyz = kp[..., order] * np.asarray(signs)
    fig = Figure(figsize=(7.5, 7.0), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    estimated = np.flatnonzero(np.isfinite(xyz).all(axis=(1, 2)))
    if len(estimated):
        for i, (label, colour) in enumerate(zip(KEYPOINT_LABELS, KEYPOINT_COLOURS, strict=True)):
            ax.plot(xyz[:, i, 0], xyz[:, i, 1], xyz[:, i, 2], color=colour, linewidth=1.4, label=label)
        marks = sorted({int(estimated[0]), int(estimated[-1])})
        for j, row in enumerate(marks):
            sk = skeleton_points(xyz[row])
            for a, b in SKELETON_EDGES:
                ax.plot(*np.column_stack([sk[a], sk[b]]), color="0.55", linewidth=2.2 - 0.8 * j, alpha=0.8)
            ax.scatter(*sk.T, color="0.35", s=10, depthshade=False)
            ax.text(*sk[0], f"  frame {int(frames[row])}", color="0.3", fontsize=8)
        finite = xyz[estimated].reshape(-1, 3)
        lo, hi = finite.min(axis=0), finite.max(axis=0)
        centre = 0.5 * (lo + hi)
        half = max(0.5 * float((hi - lo).max()), 0.25) * 1.05
        ax.legend(loc="upper left", fontsize=8, frameon=False)
    else:
        centre, half = np.zeros(3), 1.0
        ax.text2D(0.5, 0.5, "no frame has an estimate", transform=ax.transAxes, ha="center", color="tab:red")
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_zlabel(labels[2])
    n = len(frames)
    span = f"frames {int(frames[0])}–{int(frames[-1])}, " if n else ""
    ax.set_title(title or f"keypoint trajectories ({span}{len(estimated)} of {n} with an estimate)", fontsize=10)
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    return path
