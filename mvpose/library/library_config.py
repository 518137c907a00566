"""Configuration of ``mvpose build-library`` (Appendix A.3, Table 5, §3.4.1–3.4.2).

Presets live in ``configs/library/`` (``tiny``, ``standard``, ``paper``).  Every
value of Appendix A.3 is a named field; angles are degrees in files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mvpose.config.schema import from_table, meta, read_toml, to_table
from mvpose.errors import ConfigError

_DEG = meta(unit="deg", min=-360.0, max=360.0)


@dataclass(frozen=True)
class AngleRange:
    """One row of Table 5: ``steps`` values evenly spaced over [low, high] (degrees).

    With ``steps == 1`` the single value is ``low``.  Table 5 prints the
    columns as "upper, lower"; we read each row as [first, last] in the
    order printed (e.g. ψt: -180 … 157.5 in 16 steps of 22.5°).
    """

    low: float = field(metadata=_DEG)
    high: float = field(metadata=_DEG)
    steps: int = field(metadata=meta(min=1, max=1000))


@dataclass(frozen=True)
class PoseGridConfig:
    """The discretised pose space (§3.4.1, Table 5) and its filters (eq. 21, collisions)."""

    phi_t: AngleRange = field(default_factory=lambda: AngleRange(75.0, 90.0, 3))
    theta_t: AngleRange = field(default_factory=lambda: AngleRange(80.0, 100.0, 3))
    psi_t: AngleRange = field(default_factory=lambda: AngleRange(-180.0, 157.5, 16))
    phi_h: AngleRange = field(default_factory=lambda: AngleRange(-30.0, 0.0, 2))
    psi_h: AngleRange = field(default_factory=lambda: AngleRange(-30.0, 30.0, 3))
    phi_s: AngleRange = field(default_factory=lambda: AngleRange(-45.0, 144.0, 8))
    theta_s: AngleRange = field(default_factory=lambda: AngleRange(15.0, 148.0, 8))
    psi_s: AngleRange = field(default_factory=lambda: AngleRange(-80.0, 100.0, 9))
    theta_e: AngleRange = field(default_factory=lambda: AngleRange(0.0, 140.0, 6))
    #: Apply the rule-based inequalities (21) of Appendix A.3 to each arm.
    inequalities: bool = True
    #: Reject poses whose body parts collide (§3.4.1).
    collisions: bool = True
    #: Inside-outside margin of the collision test: F_B < 1 - margin counts as inside.
    collision_margin: float = field(default=0.05, metadata=meta(min=0.0, max=0.9))
    #: Surface sampling of the collision test (m).
    collision_spacing_m: float = field(default=0.015, metadata=meta(unit="m", min=0.002, max=0.1))
    #: How Table 5 is crossed (docs/pose_grid.md): "crossed" takes every row as printed;
    #: "neutral_torso_head" keeps, of the torso lean (φt, θt) and head (φh, ψh) rows, only the
    #: value nearest the neutral pose (90°, 90°, 0°, 0°) and crosses ψt with both arms;
    #: "neutral_head" fixes only the head rows and crosses the torso lean rows (φt, θt), ψt and
    #: both arms (for subjects who lean far, e.g. configs/library/lean.toml).
    reading: str = field(default="crossed", metadata=meta(choices=("crossed", "neutral_torso_head", "neutral_head")))
    #: Drop duplicate straight arms: at θe = 0 the twist ψs moves no keypoint (it only turns
    #: the hand about the arm axis), so keep one ψs (the allowed value nearest 0°) per (φs, θs).
    dedup_straight_twist: bool = False


@dataclass(frozen=True)
class ExemplarConfig:
    """Orthographic silhouette exemplars at a fixed scale (§3.4.1)."""

    scale_px_per_m: float = field(default=60.0, metadata=meta(unit="px/m", min=5.0, max=1000.0))
    width_px: int = field(default=96, metadata=meta(unit="px", min=16, max=1024))
    height_px: int = field(default=96, metadata=meta(unit="px", min=16, max=1024))
    #: Camera elevation of the exemplar views (the real cameras look down at the person).
    elevation_deg: float = field(default=15.0, metadata=meta(unit="deg", min=-60.0, max=80.0))
    mesh_u: int = field(default=8, metadata=meta(min=3, max=64))
    mesh_v: int = field(default=12, metadata=meta(min=4, max=64))
    #: At most this many contour points are kept per exemplar (evenly along the contour).
    max_contour_points: int = field(default=128, metadata=meta(min=8, max=4096))
    #: Storage of the exemplar distance transforms: "uint8" (steps of 1/dt_steps_per_px px,
    #: clipped at 255 steps) or "float32" (exact px).
    dt_dtype: str = field(default="uint8", metadata=meta(choices=("uint8", "float32")))
    dt_steps_per_px: int = field(default=4, metadata=meta(min=1, max=64))


@dataclass(frozen=True)
class TreeConfig:
    """The hybrid exemplar tree (§3.4.2, Fig. 4, Appendix A.3)."""

    #: Construction: "hybrid" (appearance-based, Fig. 4) or "kmeans" (joint-angle k-means, §4.1).
    method: str = field(default="hybrid", metadata=meta(choices=("hybrid", "kmeans")))
    #: N*: the most exemplars of the coarser grid grouped by appearance into the top L* levels
    #: (a larger coarse grid is thinned evenly to N*).
    n_star: int = field(default=20000, metadata=meta(min=2, max=10_000_000))
    #: B: branching ratio of the non-leaf levels.
    branching: int = field(default=10, metadata=meta(min=2, max=1000))
    #: L*: levels built by partitional (quadratic) clustering.
    l_star: int = field(default=3, metadata=meta(min=1, max=10))
    #: L: levels of the final tree (leaves S_L point to their pose sets Π_s).
    levels: int = field(default=4, metadata=meta(min=2, max=12))
    #: Angle-step multiplier of the coarser grid that gives the N* exemplars.
    coarse_factor: int = field(default=2, metadata=meta(min=1, max=16))
    seed: int = field(default=0, metadata=meta(min=0))


@dataclass(frozen=True)
class BuildConfig:
    """How the build runs (not part of the library's identity)."""

    chunk_size: int = field(default=50_000, metadata=meta(min=100, max=10_000_000))
    n_jobs: int = field(default=2, metadata=meta(min=1, max=256))
    #: Render every leaf prototype's distance transform at build time and store it in the library
    #: (section ``leaf_dts``, memory-mapped by ``estimate``): pose selection then renders no leaf per frame.
    #: W x H bytes per leaf with uint8 DTs (9 KB at 96 x 96: 184 MB for 20 000 leaves).  Off, ``estimate``
    #: renders the leaves it meets on demand, with the same results.
    store_leaf_dts: bool = True


@dataclass(frozen=True)
class LibraryConfig:
    """Everything ``mvpose build-library`` needs."""

    name: str = "library"
    grid: PoseGridConfig = field(default_factory=PoseGridConfig)
    exemplars: ExemplarConfig = field(default_factory=ExemplarConfig)
    tree: TreeConfig = field(default_factory=TreeConfig)
    build: BuildConfig = field(default_factory=BuildConfig)

    def to_dict(self) -> dict:
        return to_table(self)

    def identity(self) -> dict:
        """The part of the configuration that defines the library's content (not how it was built)."""
        d = self.to_dict()
        d.pop("build")
        return d


def library_config_from_dict(table: dict, source: str) -> LibraryConfig:
    config = from_table(LibraryConfig, table, source)
    t = config.tree
    if t.l_star >= t.levels:
        raise ConfigError(f"{source}: tree.l_star ({t.l_star}) must be smaller than tree.levels ({t.levels})")
    for name in ("phi_t", "theta_t", "psi_t", "phi_h", "psi_h", "phi_s", "theta_s", "psi_s", "theta_e"):
        r: AngleRange = getattr(config.grid, name)
        if r.steps > 1 and r.high <= r.low:
            raise ConfigError(f"{source}: grid.{name}: high ({r.high}) must exceed low ({r.low}) when steps > 1")
    return config


def load_library_config(path: str | Path) -> LibraryConfig:
    """Load and validate a library preset (``configs/library/*.toml``)."""
    return library_config_from_dict(read_toml(path), str(path))
