"""Configuration of ``mvpose simulate``: cameras, scene effects and the sequences to write.

Loaded from TOML (``configs/sim/*.toml``) into frozen dataclasses and
validated once; every unknown key, wrong type or value out of range is a
:class:`~mvpose.errors.ConfigError` naming the file and the key.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from mvpose.config.schema import from_table, meta, read_toml, to_table
from mvpose.errors import ConfigError, MvposeError


@dataclass(frozen=True)
class CameraRigConfig:
    """Calibrated cameras around the platform (§4: three cameras at 2–3 m height, 3–6 m away)."""

    count: int = field(default=3, metadata=meta(min=1, max=16))
    width: int = field(default=640, metadata=meta(unit="px", min=64, max=4096))
    height: int = field(default=480, metadata=meta(unit="px", min=48, max=4096))
    horizontal_fov_deg: float = field(default=62.0, metadata=meta(unit="deg", min=20.0, max=120.0))
    #: Azimuth of each camera around the platform centre; empty = spread evenly from azimuth_start_deg.
    azimuths_deg: tuple[float, ...] = field(default=(), metadata=meta(unit="deg", min=-360.0, max=360.0))
    azimuth_start_deg: float = field(default=-35.0, metadata=meta(unit="deg", min=-360.0, max=360.0))
    azimuth_span_deg: float = field(default=250.0, metadata=meta(unit="deg", min=0.0, max=360.0))
    distance_m: tuple[float, float] = field(default=(4.0, 5.5), metadata=meta(unit="m", min=0.5, max=30.0))
    height_m: tuple[float, float] = field(default=(2.2, 2.9), metadata=meta(unit="m", min=0.2, max=10.0))
    look_at_height_m: float = field(default=1.0, metadata=meta(unit="m", min=0.0, max=3.0))
    radial_distortion: tuple[float, float] = field(default=(-0.06, 0.01), metadata=meta(min=-1.0, max=1.0))
    #: A calibration file (Pose2Sim TOML or any format ``mvpose.cameras.read_any_calibration`` reads), relative
    #: to the preset: the cameras are those of the file (names, sizes, intrinsics, distortion, poses; world
    #: +Z up, floor z = 0) instead of a random rig, and no other key of [cameras] may be given.
    calibration: str = ""


@dataclass(frozen=True)
class EffectsConfig:
    """Scene effects of the complex environment; each can be switched off."""

    textures: bool = True
    props: bool = True
    distractor_people: int = field(default=3, metadata=meta(min=0, max=20))
    train: bool = True
    lighting_drift: bool = True
    lighting_steps: int = field(default=2, metadata=meta(min=0, max=10))
    shadows: bool = True
    noise_sigma: float = field(default=0.008, metadata=meta(doc="std of sensor noise, [0,1] scale", min=0.0, max=0.2))
    #: Largest relative change of the slow lighting drift (auto exposure, clouds), and the size range of each
    #: switched step; ``lighting_step_sign`` "down" makes every first step of a pair a drop (a light switched
    #: off), "random" drops 70 % of them.
    lighting_drift_amplitude: float = field(default=0.15, metadata=meta(min=0.0, max=0.5))
    lighting_step_size: tuple[float, float] = field(default=(0.2, 0.4), metadata=meta(min=0.0, max=0.9))
    lighting_step_sign: str = field(default="random", metadata=meta(choices=("random", "down", "up")))
    #: Textured clutter (mvpose.simulate.clutter): contrast of a fine solid texture of ``clutter_cell_m`` cells
    #: over every static surface, with flat-coloured patches of 15 times that size; 0 leaves the scene as is.
    clutter: float = field(default=0.0, metadata=meta(min=0.0, max=1.0))
    clutter_cell_m: float = field(default=0.02, metadata=meta(unit="m", min=0.002, max=0.5))
    #: Lossy video: every frame passes through JPEG at this quality before the video encoder (8 x 8 block
    #: quantisation, as MPEG-4 Part 2 does), while the plates stay lossless PNG; 0: frames go to the encoder
    #: as rendered.
    lossy_quality: int = field(default=0, metadata=meta(min=0, max=100))
    #: People walking straight through the cameras' view, passing the acting-area centre at a distance drawn
    #: from ``bystander_distance_m`` (beyond the subject as seen from some cameras), one after another.
    bystanders: int = field(default=0, metadata=meta(min=0, max=10))
    bystander_distance_m: tuple[float, float] = field(default=(2.0, 3.0), metadata=meta(unit="m", min=0.5, max=8.0))
    #: A large object (a textured box 1 m wide, 2 m tall) crossing close in front of the first camera once.
    passing_object: bool = False
    #: The subject's body family: the actor's own superquadrics (the estimator's family) or capsules
    #: (elliptical cylinders with half-ellipsoid caps, no squareness, no tapering) of the same sizes.
    subject_body: str = field(default="superquadric", metadata=meta(choices=("superquadric", "capsule")))
    #: Clothing colours moved this fraction of the way towards the scene's mean colour (camouflage).
    camouflage: float = field(default=0.0, metadata=meta(min=0.0, max=1.0))


@dataclass(frozen=True)
class Keypoints2DConfig:
    """Synthetic 2D detections written beside each sequence (``keypoints2d/``, OpenPose's JSON layout): the
    ground truth projected with a detector's errors (mvpose.keypoints2d.simulated, docs/keypoints2d.md)."""

    write: bool = False
    skeleton: str = field(default="BLAZEPOSE", metadata=meta(choices=("BLAZEPOSE", "BODY_25", "COCO_17", "HALPE_26")))
    #: Position error per joint and axis (std, px), correlated from frame to frame by ``noise_correlation``.
    noise_px: float = field(default=3.0, metadata=meta(unit="px", min=0.0, max=100.0))
    noise_correlation: float = field(default=0.6, metadata=meta(min=0.0, max=0.99))
    #: Share of joints not found; share of views with nobody found; share of joints placed far off, with
    #: a low confidence.
    miss_rate: float = field(default=0.03, metadata=meta(min=0.0, max=1.0))
    empty_rate: float = field(default=0.01, metadata=meta(min=0.0, max=1.0))
    outlier_rate: float = field(default=0.01, metadata=meta(min=0.0, max=1.0))
    #: Share of views whose left/right labels are swapped, in runs of ``swap_frames`` frames on average.
    swap_rate: float = field(default=0.05, metadata=meta(min=0.0, max=0.95))
    swap_frames: float = field(default=5.0, metadata=meta(min=1.0, max=1000.0))
    #: Confidence of the joints found, drawn from [low, high].
    confidence: tuple[float, float] = field(default=(0.7, 1.0), metadata=meta(min=0.01, max=1.0))


@dataclass(frozen=True)
class SequenceSpec:
    """One sequence to write."""

    name: str
    actor: int = field(default=0, metadata=meta(min=0, max=99))
    outfit: int = field(default=0, metadata=meta(min=0, max=99))
    duration_s: float = field(default=10.0, metadata=meta(unit="s", min=0.05, max=600.0))
    #: Activities of the procedural motion generator, in order (empty = a random mix).
    activities: tuple[str, ...] = ()
    #: Additional foreground persons (multi-person scenes), each with its own ground truth.
    extra_persons: int = field(default=0, metadata=meta(min=0, max=2))
    seed_offset: int = field(default=0, metadata=meta(min=0, max=1_000_000))
    #: A deliberate failure, to test automatic re-initialisation (§3.7): these cameras (0-based) give black
    #: frames during ``blackout_s`` = [start, end) seconds.
    blackout_cameras: tuple[int, ...] = field(default=(), metadata=meta(min=0, max=15))
    blackout_s: tuple[float, float] = field(default=(0.0, 0.0), metadata=meta(unit="s", min=0.0, max=600.0))
    #: Write the empty-scene plates (``background/``).  False mimics real footage in which the subject is
    #: in view in every frame, so ``estimate`` must learn the background from the clip.
    plates: bool = True
    #: Where the subject starts on the floor (x, y) m, and which way it then faces: degrees about +Z, 0
    #: faces +X, or "random" (drawn from the sequence seed).
    start_xy: tuple[float, float] = field(default=(0.0, 0.0), metadata=meta(unit="m", min=-50.0, max=50.0))
    heading_deg: str | float = field(default="random", metadata=meta(unit="deg", min=-360.0, max=360.0))


@dataclass(frozen=True)
class SimulationConfig:
    """Everything ``mvpose simulate`` needs besides the output folder."""

    seed: int = field(default=0, metadata=meta(min=0, max=2**31 - 1))
    frame_rate: float = field(default=20.0, metadata=meta(unit="Hz", min=1.0, max=240.0))
    #: Target mean vertex distance of the actors' bodies to the generic model (paper: 2.5–4 cm).
    actor_deviation_cm: tuple[float, float] = field(default=(2.5, 4.0), metadata=meta(unit="cm", min=0.0, max=20.0))
    cameras: CameraRigConfig = field(default_factory=CameraRigConfig)
    effects: EffectsConfig = field(default_factory=EffectsConfig)
    keypoints2d: Keypoints2DConfig = field(default_factory=Keypoints2DConfig)
    #: Also write ``truth/<camera>/<frame>.png`` per frame: 255 where the subject is the nearest surface,
    #: 128 where another moving thing is (people, train, object), 0 for the static scene (shadows included),
    #: to measure segmentation against.
    truth_masks: bool = False
    sequences: tuple[SequenceSpec, ...] = ()

    def to_dict(self) -> dict:
        return to_table(self)

    def with_overrides(self, **kwargs) -> SimulationConfig:
        return replace(self, **kwargs)


def _sequences(items, where: str) -> tuple[SequenceSpec, ...]:
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{where}: expected at least one [[sequences]] table")
    specs = tuple(from_table(SequenceSpec, t, f"{where}[{i}]") for i, t in enumerate(items))
    names = [s.name for s in specs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{where}: sequence names must be unique; repeated: {', '.join(dup)}")
    for s in specs:
        if not s.name or any(c in s.name for c in "/\\:") or s.name.startswith("."):
            raise ConfigError(f"{where}: sequence name {s.name!r} is not a valid folder name")
    return specs


def simulation_config_from_dict(table: dict, source: str) -> SimulationConfig:
    """Validate a parsed TOML table (``source`` names the file in errors)."""
    table = dict(table)
    seqs = table.pop("sequences", None)
    if seqs is None:
        raise ConfigError(f"{source}: no [[sequences]] given; add at least one [[sequences]] table with a name")
    config = from_table(SimulationConfig, table, source)
    if config.cameras.calibration:
        config = replace(config, cameras=_calibration_rig(config.cameras, table.get("cameras", {}), source))
    specs = _sequences(seqs, f"{source} sequences")
    for s in specs:
        if isinstance(s.heading_deg, str) and s.heading_deg != "random":
            raise ConfigError(
                f'{source}: sequence {s.name!r}: heading_deg = {s.heading_deg!r}: give degrees or "random"'
            )
        bad = [c for c in s.blackout_cameras if c >= config.cameras.count]
        if bad:
            raise ConfigError(
                f"{source}: sequence {s.name!r}: blackout_cameras {bad} do not exist (cameras are 0 to "
                f"{config.cameras.count - 1})"
            )
        if s.blackout_s[1] < s.blackout_s[0]:
            raise ConfigError(f"{source}: sequence {s.name!r}: blackout_s must be [start, end] with start <= end")
    return replace(config, sequences=specs)


def _calibration_rig(rig: CameraRigConfig, given: dict, source: str) -> CameraRigConfig:
    """``rig`` with its calibration file resolved against the preset's folder and ``count`` its cameras'."""
    from mvpose.cameras.calibration_formats import read_any_calibration

    others = sorted(k for k in given if k != "calibration")
    if others:
        raise ConfigError(
            f"{source}: cameras.calibration takes the cameras from {rig.calibration}; leave out "
            f"{', '.join(f'cameras.{k}' for k in others)}"
        )
    path = Path(rig.calibration)
    if not path.is_absolute():
        path = Path(source).parent / path
    if not path.exists():
        raise ConfigError(f"{source}: cameras.calibration = {rig.calibration!r}: {path} does not exist")
    try:
        cameras = read_any_calibration(path.resolve())
    except MvposeError as exc:
        raise ConfigError(f"{source}: cameras.calibration = {rig.calibration!r}: {exc}") from None
    if not cameras:
        raise ConfigError(f"{source}: cameras.calibration = {rig.calibration!r}: the file holds no camera")
    return replace(rig, calibration=str(path.resolve()), count=len(cameras))


def load_simulation_config(path: str | Path) -> SimulationConfig:
    """Load and validate a simulation preset (``configs/sim/*.toml``)."""
    return simulation_config_from_dict(read_toml(path), str(path))
