"""The generic upper-body shape model of §3.2: tapered superquadrics on a kinematic tree.

Parts, in a fixed order (``PART_NAMES``): torso, neck, head, left upper arm,
left lower arm, left hand, right upper arm, right lower arm, right hand.
Each part is a superquadric (eq. 1) with parameters (a1, a2, a3, e1, e2, tx,
ty), centred in its own local frame with its long axis along local z.  The
joint frames and the Euler-angle convention of each joint are in
``docs/body_model.md`` and in :mod:`mvpose.body.kinematics`.

The dimensions come from a TOML file; :func:`load_body_model` with no path
loads the generic adult male shipped with the package
(``mvpose/data/body_generic.toml``).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from mvpose.config.schema import from_table, meta, read_toml, to_table
from mvpose.errors import ConfigError

PART_NAMES: tuple[str, ...] = (
    "torso",
    "neck",
    "head",
    "l_upper_arm",
    "l_lower_arm",
    "l_hand",
    "r_upper_arm",
    "r_lower_arm",
    "r_hand",
)
PARENT: tuple[int, ...] = (-1, 0, 0, 0, 3, 4, 0, 6, 7)

#: Keypoints B of eq. 7, in the order of docs/contracts.md.
KEYPOINT_NAMES: tuple[str, ...] = (
    "torso_center",
    "head_center",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
)
#: The part that carries each keypoint (used for keypoint Jacobians).
KEYPOINT_PART: tuple[int, ...] = (0, 2, 3, 4, 5, 6, 7, 8)

#: Names of the 13 joint angles of eq. 3, in order.
ANGLE_NAMES: tuple[str, ...] = (
    "phi_t",
    "theta_t",
    "psi_t",
    "phi_h",
    "psi_h",
    "phi_s_l",
    "theta_s_l",
    "psi_s_l",
    "theta_e_l",
    "phi_s_r",
    "theta_s_r",
    "psi_s_r",
    "theta_e_r",
)
N_ANGLES = 13
N_DOF = 16  # 13 angles + root x


def _dof_part_mask() -> np.ndarray:
    """(13, P) bool: which parts each joint angle moves (the kinematic tree)."""
    mask = np.zeros((N_ANGLES, len(PART_NAMES)), dtype=np.bool_)
    mask[0:3, :] = True  # torso angles move everything
    mask[3:5, 2] = True  # head
    mask[5:8, 3:6] = True  # left shoulder: upper arm, lower arm, hand
    mask[8, 4:6] = True  # left elbow
    mask[9:12, 6:9] = True  # right shoulder
    mask[12, 7:9] = True  # right elbow
    return mask


_POS = meta(unit="m", min=1e-3, max=1.0)
_SQUARE = meta(doc="squareness", min=0.05, max=2.0)
_TAPER = meta(doc="tapering", min=-0.95, max=0.95)


@dataclass(frozen=True)
class SuperquadricSpec:
    """One body part: eq. 1 parameters and the centre offset in its joint frame (m)."""

    a1: float = field(metadata=_POS)
    a2: float = field(metadata=_POS)
    a3: float = field(metadata=_POS)
    e1: float = field(metadata=_SQUARE)
    e2: float = field(metadata=_SQUARE)
    tx: float = field(default=0.0, metadata=_TAPER)
    ty: float = field(default=0.0, metadata=_TAPER)
    centre: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0), metadata=meta(unit="m", min=-1.0, max=1.0))

    def params(self) -> np.ndarray:
        return np.array([self.a1, self.a2, self.a3, self.e1, self.e2, self.tx, self.ty])


@dataclass(frozen=True)
class JointSpec:
    """Joint locations in the torso frame and limb lengths (m)."""

    neck_base: tuple[float, float, float] = field(metadata=meta(unit="m", min=-1.0, max=1.0))
    head_pivot: tuple[float, float, float] = field(metadata=meta(unit="m", min=-1.0, max=1.0))
    left_shoulder: tuple[float, float, float] = field(metadata=meta(unit="m", min=-1.0, max=1.0))
    upper_arm_length: float = field(metadata=meta(unit="m", min=0.05, max=1.0))
    lower_arm_length: float = field(metadata=meta(unit="m", min=0.05, max=1.0))


@dataclass(frozen=True)
class BodyModelSpec:
    """The TOML file of a body model, validated."""

    name: str
    joints: JointSpec
    torso: SuperquadricSpec
    neck: SuperquadricSpec
    head: SuperquadricSpec
    upper_arm: SuperquadricSpec
    lower_arm: SuperquadricSpec
    hand: SuperquadricSpec


def _mirror(v: tuple[float, float, float]) -> tuple[float, float, float]:
    return (v[0], -v[1], v[2])


@dataclass(frozen=True, eq=False)
class BodyModel:
    """The articulated superquadric body, as contiguous arrays for the kernels.

    Attributes
    ----------
    spec : the validated specification it was built from.
    sq_params : (P, 7) float64, superquadric parameters (a1, a2, a3, e1, e2, tx, ty) per part.
    part_centres : (P, 3) float64, superquadric centre in the part's joint frame (m).
    joint_offsets : (4, 3) float64, torso-frame points: neck base, head pivot,
        left shoulder, right shoulder (m).
    limb_lengths : (2,) float64, upper and lower arm lengths (m).
    parent : (P,) int64, parent part index (-1 for the torso).
    dof_part_mask : (13, P) bool, which parts each joint angle moves.
    """

    spec: BodyModelSpec
    sq_params: np.ndarray
    part_centres: np.ndarray
    joint_offsets: np.ndarray
    limb_lengths: np.ndarray
    parent: np.ndarray = field(default_factory=lambda: np.array(PARENT, dtype=np.int64))
    dof_part_mask: np.ndarray = field(default_factory=_dof_part_mask)
    part_names: tuple[str, ...] = PART_NAMES

    @property
    def n_parts(self) -> int:
        return len(self.part_names)

    @property
    def name(self) -> str:
        return self.spec.name

    def to_dict(self) -> dict:
        """Plain-dict form of the specification (for provenance in files)."""
        return to_table(self.spec)

    def fingerprint(self) -> str:
        """SHA-256 of the specification: libraries built for another body are refused by it."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    @classmethod
    def from_spec(cls, spec: BodyModelSpec) -> BodyModel:
        parts = [spec.torso, spec.neck, spec.head]
        parts_l = [spec.upper_arm, spec.lower_arm, spec.hand]
        params = [p.params() for p in parts + parts_l + parts_l]
        centres = [p.centre for p in parts + parts_l] + [_mirror(p.centre) for p in parts_l]
        j = spec.joints
        offsets = [j.neck_base, j.head_pivot, j.left_shoulder, _mirror(j.left_shoulder)]
        arrays = {
            "sq_params": np.ascontiguousarray(params, dtype=np.float64),
            "part_centres": np.ascontiguousarray(centres, dtype=np.float64),
            "joint_offsets": np.ascontiguousarray(offsets, dtype=np.float64),
            "limb_lengths": np.array([j.upper_arm_length, j.lower_arm_length], dtype=np.float64),
        }
        for a in arrays.values():
            a.setflags(write=False)
        return cls(spec=spec, **arrays)


def body_model_from_dict(table: dict, source: str = "<dict>") -> BodyModel:
    """Build a model from a parsed TOML table; ``source`` names it in errors."""
    return BodyModel.from_spec(from_table(BodyModelSpec, table, source))


def load_body_model(path: str | Path | None = None) -> BodyModel:
    """Load a body model TOML; ``None`` loads the generic model shipped with mvpose."""
    if path is None:
        ref = resources.files("mvpose") / "data" / "body_generic.toml"
        with resources.as_file(ref) as p:
            return body_model_from_dict(read_toml(p), str(p))
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"body model file not found: {path}")
    return body_model_from_dict(read_toml(path), str(path))
