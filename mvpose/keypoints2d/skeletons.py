"""The 2D keypoint layouts of common detectors, mapped to the joints mvpose uses.

A detector writes one (x, y, confidence) triple per landmark in its own order;
:class:`Skeleton` says which landmark index is which of the joints in
:data:`JOINTS`: the arm joints that the keypoints B of eq. 7 need (shoulders,
elbows, wrists), the hips (for the torso centre) and the face landmarks (for
the head centre).  A skeleton that lacks a joint maps it to nothing.

Layouts (the skeleton names are Pose2Sim's):

* ``BLAZEPOSE``: MediaPipe Pose, 33 landmarks (0 nose, 2/5 left/right eye,
  7/8 left/right ear, 11/12 shoulders, 13/14 elbows, 15/16 wrists, 23/24 hips).
* ``BODY_25``: OpenPose's body model, 25 keypoints (0 nose, 1 neck, 2-4 right
  shoulder, elbow, wrist, 5-7 left, 8 mid hip, 9/12 right/left hip, 15/16
  right/left eye, 17/18 right/left ear).
* ``COCO_17``: the COCO keypoints (0 nose, 1/2 left/right eye, 3/4 ears,
  5/6 shoulders, 7/8 elbows, 9/10 wrists, 11/12 hips, then knees and ankles).
* ``HALPE_26``: COCO's 17, then 17 head top, 18 neck, 19 hip centre and the
  feet (AlphaPose, RTMPose).

"Left" is the person's left, as every one of these detectors labels it.
"""

from __future__ import annotations

from dataclasses import dataclass

from mvpose.errors import MvposeError

#: The joints a skeleton may map, in the order of the joint axis of :meth:`Skeleton.joint_indices`.
JOINTS: tuple[str, ...] = (
    "nose", "l_eye", "r_eye", "l_ear", "r_ear",
    "l_shoulder", "l_elbow", "l_wrist",
    "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "r_hip",
)  # fmt: skip
#: The arm joints, in the order of :data:`mvpose.sequence.pose_table.KEYPOINT_NAMES` (after the two centres).
ARM_JOINTS: tuple[str, ...] = ("l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist")
#: The face joints the head centre is made from.
HEAD_JOINTS: tuple[str, ...] = ("nose", "l_eye", "r_eye", "l_ear", "r_ear")
#: Left joint -> its right counterpart.
LEFT_RIGHT: dict[str, str] = {
    "l_eye": "r_eye", "l_ear": "r_ear", "l_shoulder": "r_shoulder", "l_elbow": "r_elbow",
    "l_wrist": "r_wrist", "l_hip": "r_hip",
}  # fmt: skip


class KeypointError(MvposeError, ValueError):
    """2D keypoint detections are missing, malformed or do not fit the skeleton or the cameras."""


@dataclass(frozen=True)
class Skeleton:
    """A detector's keypoint layout: ``name``, ``n_keypoints`` per person, and ``joints``
    (joint name of :data:`JOINTS` -> index into the detector's keypoints; joints it lacks are absent)."""

    name: str
    n_keypoints: int
    joints: dict[str, int]

    def __post_init__(self) -> None:
        unknown = sorted(set(self.joints) - set(JOINTS))
        if unknown:
            raise KeypointError(f"skeleton {self.name}: unknown joint name(s) {unknown}; use those of {JOINTS}")
        bad = {k: v for k, v in self.joints.items() if not 0 <= v < self.n_keypoints}
        if bad:
            raise KeypointError(f"skeleton {self.name}: joint indices {bad} outside 0..{self.n_keypoints - 1}")

    def index(self, joint: str) -> int | None:
        """The detector's index of ``joint`` (a name of :data:`JOINTS`), None when it has no such landmark."""
        if joint not in JOINTS:
            raise KeypointError(f"unknown joint {joint!r}; the joints are {', '.join(JOINTS)}")
        return self.joints.get(joint)

    def joint_indices(self) -> tuple[int, ...]:
        """The detector's index of each joint of :data:`JOINTS` in order, -1 where it has none."""
        return tuple(self.joints.get(j, -1) for j in JOINTS)


BLAZEPOSE = Skeleton(
    "BLAZEPOSE",
    33,
    {"nose": 0, "l_eye": 2, "r_eye": 5, "l_ear": 7, "r_ear": 8, "l_shoulder": 11, "r_shoulder": 12,
     "l_elbow": 13, "r_elbow": 14, "l_wrist": 15, "r_wrist": 16, "l_hip": 23, "r_hip": 24},
)  # fmt: skip
BODY_25 = Skeleton(
    "BODY_25",
    25,
    {"nose": 0, "r_shoulder": 2, "r_elbow": 3, "r_wrist": 4, "l_shoulder": 5, "l_elbow": 6, "l_wrist": 7,
     "r_hip": 9, "l_hip": 12, "r_eye": 15, "l_eye": 16, "r_ear": 17, "l_ear": 18},
)  # fmt: skip
_COCO = {"nose": 0, "l_eye": 1, "r_eye": 2, "l_ear": 3, "r_ear": 4, "l_shoulder": 5, "r_shoulder": 6,
         "l_elbow": 7, "r_elbow": 8, "l_wrist": 9, "r_wrist": 10, "l_hip": 11, "r_hip": 12}  # fmt: skip
COCO_17 = Skeleton("COCO_17", 17, dict(_COCO))
HALPE_26 = Skeleton("HALPE_26", 26, dict(_COCO))

#: Every known skeleton by name; the keypoint counts differ, so a count names its skeleton.
SKELETONS: dict[str, Skeleton] = {s.name: s for s in (BLAZEPOSE, BODY_25, COCO_17, HALPE_26)}


def skeleton_by_name(name: str) -> Skeleton:
    """The skeleton called ``name`` (case-insensitive: ``blazepose``, ``body_25``, ``coco_17``, ``halpe_26``)."""
    key = str(name).strip().upper()
    if key not in SKELETONS:
        raise KeypointError(f"unknown skeleton {name!r}; choose one of {', '.join(SKELETONS)}")
    return SKELETONS[key]


def skeleton_for_count(n_keypoints: int) -> Skeleton | None:
    """The skeleton with ``n_keypoints`` keypoints per person, None when no known skeleton has that many."""
    for s in SKELETONS.values():
        if s.n_keypoints == n_keypoints:
            return s
    return None
