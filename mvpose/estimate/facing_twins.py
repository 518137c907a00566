"""Front/back twins of candidate poses: both facings scored on equal terms (beside §3.6.2–3.6.3).

Silhouettes hardly tell a person's front from their back when the cameras stand in front of and behind
them: the pose turned by 180° about the vertical with the arms exchanged is the reflection of the body
through its frontal plane, and in orthographic projection it casts exactly the same silhouettes.  Which
facing the cascade proposes then depends on which of the two the matching happened to find; the twin of
each of the best detections lets rendering verification (and the temporal integration after it) compare
both facings of the same arms.  In eq. 3's angles the twin of (π, x) is

    φt' = π − φt (side lean mirrored), θt' = θt, ψt' = ψt + π, φh' = φh, ψh' = −ψh,
    (φs, θs, ψs, θe)_left' = (φs, θs, ψs, θe)_right and the other way round,

with the same root x (tested: the twin's keypoints are the original's reflected through the frontal plane
through x).
"""

from __future__ import annotations

import numpy as np

_TWO_PI = 2.0 * np.pi


def twin_poses(poses) -> np.ndarray:
    """(N, 13) front/back twins (rad) of poses (N, 13) (module docstring); ψt wrapped to [−π, π)."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 13)
    t = p.copy()
    t[:, 0] = np.pi - p[:, 0]
    t[:, 2] = (p[:, 2] + 2.0 * np.pi) % _TWO_PI - np.pi
    t[:, 4] = -p[:, 4]
    t[:, 5:9] = p[:, 9:13]
    t[:, 9:13] = p[:, 5:9]
    return t


def facing_of(poses) -> np.ndarray:
    """(N,) unit ground-plane facing directions (x, y) of poses (N, 13): the torso's heading ψt."""
    p = np.asarray(poses, dtype=np.float64).reshape(-1, 13)
    return np.stack([np.cos(p[:, 2]), np.sin(p[:, 2])], axis=1)


def other_facing(reference, poses) -> np.ndarray:
    """(N,) bool: poses (N, 13) face away (more than 90°) from the ``reference`` pose (13,)."""
    f = facing_of(poses)
    r = facing_of(np.asarray(reference, dtype=np.float64)[None])[0]
    return f @ r < 0.0


def penalise_other_facing(reference, poses, score, penalty: float) -> tuple[np.ndarray, np.ndarray]:
    """Scores (N,) of ``poses`` (N, 13) with ``penalty`` (log-likelihood) taken from those facing away from the
    ``reference`` pose (13,) (:func:`other_facing`), and the order (N,) that ranks them best first (stable)."""
    s = np.asarray(score, dtype=np.float64).copy()
    if len(s):
        s[other_facing(reference, poses)] -= float(penalty)
    return s, np.argsort(-s, kind="stable")


__all__ = ["facing_of", "other_facing", "penalise_other_facing", "twin_poses"]
