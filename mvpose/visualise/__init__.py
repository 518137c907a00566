"""Visual checks of results: the estimated model drawn over the camera views, keypoint trajectories in 3D.

* :mod:`mvpose.visualise.overlay`: draw the model's silhouette outline and keypoint skeleton over one
  camera image, tile the views side by side with a header line (frame, likelihood).
* :mod:`mvpose.visualise.trajectory_plot`: the 3D plot of the keypoint trajectories (matplotlib, Agg).
* :mod:`mvpose.visualise.render_results`: ``mvpose render``, a results folder over its sequence folder
  into ``overlay.mp4``, optional PNG frames and ``trajectories.png``.
* :mod:`mvpose.visualise.stage_pictures`: ``mvpose render --stages``, per frame and camera what each stage
  saw (segmentation, cleaned subject mask, carved blobs, each stage's best hypotheses) into ``stages/``.
"""

from __future__ import annotations

from mvpose.errors import MvposeError


class RenderError(MvposeError, ValueError):
    """A results folder, pose file or option given to ``mvpose render`` is unusable; the message says how to fix it."""


class RenderWarning(UserWarning):
    """The overlay can be drawn but something is off (e.g. the keypoints do not fit the body model)."""
