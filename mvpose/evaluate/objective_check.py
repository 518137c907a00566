"""Search or objective: does eq. 9 prefer the reference pose to the estimate? (§3.6.2–3.6.3)

When an estimate is wrong, either the cascade never proposed the right pose (a *search* failure: more
candidates, a wider grid or a better optimisation would fix it) or it proposed it and eq. 9 scored a wrong
pose higher (an *objective* failure: the features, the body model or the likelihood must change, and a wider
search makes things worse).  This check tells the two apart frame by frame, on any sequence with a reference:
ground truth, or 2D detections triangulated by ``mvpose triangulate-keypoints``.

For each frame asked for, after re-running the pre-processing from the sequence's first frame (the
background models carry over):

1. the reference keypoints are fitted by the body model (the inverse kinematics of §3.7, started from the
   estimate and from its front/back twin, the better fit kept): the reference *as the model can show it*;
2. that fit is refined by the local optimisation of §3.6.3 (the pose the cascade would reach from it);
3. the estimate, the fit and the refined fit are scored by eq. 9 exactly as the run scored its candidates
   (the run's mesh, edge margin, chamfer cap; silhouettes only), and each one's arm-joint distance to the
   reference is measured (shoulders, elbows, wrists, cm).

The verdict of a frame is ``search`` when the fit or the refined fit scores higher than the estimate, else
``objective``.  Frames whose reference lacks an arm joint, or which have no estimate or no subject, are left
out.  docs/objective_check.md shows how to read it on the project's sequences.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mvpose.body.kinematics import keypoints as body_keypoints
from mvpose.errors import MvposeError
from mvpose.estimate.facing_twins import twin_poses
from mvpose.evaluate.pose_errors import ARM_JOINTS, arm_errors_cm
from mvpose.sequence.pose_table import PoseTable

#: IK weights of the reference keypoints: the arms, the torso centre weakly (its definition differs between
#: skeletons: mid-hips and shoulders for triangulated detections), not the head centre (ears vs head).
FIT_WEIGHTS = np.array([0.3, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])


@dataclass(frozen=True)
class ObjectiveCheckFrame:
    """One frame of the check: arm-joint distances to the reference (cm) and eq. 9 scores (log-likelihood)."""

    frame: int
    estimate_cm: float
    fit_cm: float
    refined_cm: float
    estimate_score: float
    fit_score: float
    refined_score: float

    @property
    def verdict(self) -> str:
        """``search`` if eq. 9 prefers the (refined) reference fit to the estimate, else ``objective``."""
        return "search" if max(self.fit_score, self.refined_score) > self.estimate_score else "objective"


def _rows_by_frame(table: PoseTable, *, poses: bool) -> dict[int, int]:
    """Frame -> first row of person 0 (or any person) with a pose (``poses``) or with all arm keypoints."""
    arms = list(ARM_JOINTS)
    rows: dict[int, int] = {}
    for i, f in enumerate(np.asarray(table.frame)):
        if poses:
            ok = np.isfinite(table.pose[i]).all() and np.isfinite(table.root[i]).all()
        else:
            ok = np.isfinite(table.keypoints[i][arms]).all()
        if ok and int(f) not in rows:
            rows[int(f)] = i
    return rows


def check_objective(
    pipeline,
    sequence,
    estimate: PoseTable,
    reference: PoseTable,
    frames,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> list[ObjectiveCheckFrame]:
    """The check of the module docstring on ``frames`` (iterable of ints).

    ``pipeline`` : a :class:`~mvpose.estimate.single_frame.SingleFramePipeline` for ``sequence`` with the
    run's library and settings (fresh: its pre-processing starts at the sequence's first frame).
    ``estimate`` : the run's poses (``poses.csv``), ``reference`` : the reference (``groundtruth.csv`` or a
    triangulated ``poses.csv``).  ``progress(done, total)`` is called per frame pre-processed.
    """
    from mvpose.temporal.inverse_kinematics import inverse_kinematics

    wanted = sorted({int(f) for f in frames})
    if not wanted:
        raise MvposeError("objective check: no frames to check")
    n_frames = sequence.n_frames
    if wanted[0] < 0 or wanted[-1] >= n_frames:
        raise MvposeError(f"objective check: frames must lie in 0..{n_frames - 1}; got {wanted[0]}..{wanted[-1]}")
    est_rows, ref_rows = _rows_by_frame(estimate, poses=True), _rows_by_frame(reference, poses=False)
    model = pipeline.model
    verify = pipeline.verifier(None)
    out: list[ObjectiveCheckFrame] = []
    # The run pre-processed from its first frame on: so does the check.
    first = min(int(np.min(estimate.frame)), wanted[0]) if len(estimate.frame) else wanted[0]
    first = max(first, 0)
    last = wanted[-1]
    for f in range(first, last + 1):
        prepared = pipeline.prepare(f, sequence.read_frame(f), detect=False)
        if progress is not None:
            progress(f - first + 1, last - first + 1)
        if f not in wanted or f not in est_rows or f not in ref_rows:
            continue
        target = np.asarray(reference.keypoints[ref_rows[f]], np.float64)
        if prepared.features_in_view is None:
            continue
        sub = prepared.features_in_view
        e_pose = estimate.pose[est_rows[f]][None]
        e_root = estimate.root[est_rows[f]][None]
        # The target's torso and head entries may be NaN where the reference lacks them: weight 0 there.
        w = np.where(np.isfinite(target).all(axis=1), FIT_WEIGHTS, 0.0)
        t = np.nan_to_num(target)[None].repeat(2, axis=0)
        starts = np.concatenate([e_pose, twin_poses(e_pose)])
        fit = inverse_kinematics(model, t, starts, np.repeat(e_root, 2, axis=0), weights=w, max_iterations=60)
        k = int(np.argmin(fit.rms_m))
        f_pose, f_root = fit.pose[k][None], fit.root[k][None]
        r_pose, r_root = pipeline.optimise_on(sub, f_pose, f_root)
        poses = np.concatenate([e_pose, f_pose, r_pose])
        roots = np.concatenate([e_root, f_root, r_root])
        score = verify(poses, roots, None, sub, k_keep=3).shape_log_likelihood
        cm, _ = arm_errors_cm(body_keypoints(model, poses, roots), target)
        out.append(ObjectiveCheckFrame(f, *(float(x) for x in cm), *(float(x) for x in score)))
    return out


__all__ = ["ObjectiveCheckFrame", "check_objective"]
