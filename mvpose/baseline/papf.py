"""The hierarchical partitioned annealed particle filter (PAPF) of Deutscher & Reid (2005), the baseline of §4.3.

State.  One particle is s = (π, x): the 13 joint angles of eq. 3 (radians) and the
root x (torso centre, world metres), 16 numbers in :data:`DOF_NAMES` order.  The
filter is a random walk, s_t = s_{t-1} + B, B ~ N(0, P), with P the covariance of
frame-to-frame changes of (π, x) in motion data (:func:`diffusion_covariance_from_motion`;
the paper initialised it from CMU MoCap, §4.3).

Annealing (Deutscher & Reid 2005).  Each frame runs M layers.  Layer m
resamples the particle set by its weights, diffuses it, and weighs it by the
annealed likelihood w_m = p(O | s)^β_m, where β_m is chosen so that the
*survival rate* α_m = (Σ w)² / (N Σ w²) (the effective sample size over N) equals
the configured rate α (≈ 0.5 in Deutscher & Reid): an adaptive annealing
schedule that needs no scale of the log-likelihood (the σ of eq. 9 drops out).
The estimate is the weighted mean of the last layer's particles (their choice)
or its most likely particle; the last layer's weighted set carries over to the
next frame.

Hierarchical partitioning (Deutscher & Reid 2005: partitioned sampling, MacCormick &
Isard 2000, inside the annealing layers).  Layer m diffuses only the
degrees of freedom of its partition (the others are copied from the resampled
parents), with the motion covariance restricted to them, so each layer searches
a few DOFs given the better-localised ones above them in the kinematic chain.
The default schedule for the 13-DOF model (:data:`DEFAULT_PARTITIONS`, 4 layers,
against 10 layers for their 30-DOF model) follows the chain of the keypoints
B of eq. 7:

1. ``root+torso`` — x, φt, θt, ψt: place the torso centre, the shoulders and the head pivot;
2. ``head+upper_arms`` — φh, ψh and the shoulder swing and elevation φs, θs of both arms:
   place the head centre and the elbows (given the shoulders);
3. ``forearms`` — the upper-arm twist ψs and the elbow flexion θe of both arms: place the wrists
   (given the elbows; ψs only moves the forearm, so it is searched with θe);
4. ``all`` — every DOF with half the motion noise (``diffusion_scale`` 0.5): a joint
   refinement that lets the partitions correct each other.

Every layer weighs by the full-body likelihood (the paper used the same eq. 9 shape
likelihood for the PAPF as for its own system).  Angles are clipped to the joint
bounds :data:`mvpose.motion.retarget.ANGLE_BOUNDS` after each diffusion; the root
is unbounded.  Everything random is drawn from the generator passed to
:meth:`PAPFTracker.step`, so a run is deterministic under a seed.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from mvpose.body.body_model import N_ANGLES, BodyModel
from mvpose.body.kinematics import keypoints as body_keypoints
from mvpose.config.schema import from_table, meta, read_toml, to_table
from mvpose.errors import ConfigError, MvposeError
from mvpose.motion.clip import MotionClip, resample
from mvpose.motion.retarget import ANGLE_BOUNDS
from mvpose.sequence.pose_table import ANGLE_COLUMNS, ROOT_COLUMNS

#: The 16 state DOFs: the 13 angles of eq. 3 (rad), then the root x, y, z (world m).
DOF_NAMES: tuple[str, ...] = ANGLE_COLUMNS + ROOT_COLUMNS
N_DOF = len(DOF_NAMES)
#: Named DOF groups of the kinematic hierarchy, usable in partition specs (joined by "+").
DOF_GROUPS: dict[str, tuple[int, ...]] = {
    "root": (13, 14, 15),
    "torso": (0, 1, 2),
    "head": (3, 4),
    "upper_arms": (5, 6, 9, 10),
    "forearms": (7, 8, 11, 12),
    "left_arm": (5, 6, 7, 8),
    "right_arm": (9, 10, 11, 12),
    "arms": tuple(range(5, 13)),
    "angles": tuple(range(N_ANGLES)),
    "all": tuple(range(N_DOF)),
}
#: The hierarchical schedule of the module docstring, one partition per annealing layer.
DEFAULT_PARTITIONS: tuple[str, ...] = ("root+torso", "head+upper_arms", "forearms", "all")
#: Per-layer multiplier of the motion noise's standard deviation (the last, joint layer refines).
DEFAULT_DIFFUSION_SCALE: tuple[float, ...] = (1.0, 1.0, 1.0, 0.5)
#: Built-in motion data when none is given: procedural clips (mvpose.motion.procedural, its default
#: activity mix with walks and turns) of these seeds and this length, at the sequence's frame rate.
DEFAULT_MOTION_SEEDS: tuple[int, ...] = (0, 1, 2, 3)
DEFAULT_MOTION_SECONDS = 60.0
#: Frame pairs whose angles change by more than this (deg) are left out of the covariance: IK flips
#: at the Euler singularities of retargeted takes (e.g. φs of a hanging arm), not motion.
DEFAULT_MAX_ANGLE_STEP_DEG = 45.0

#: log_likelihood_fn(poses (N, 13) rad, roots (N, 3) m) -> (N,) log p(O | π, x).
LogLikelihoodFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def parse_partition(spec: str) -> np.ndarray:
    """Sorted DOF indices (into :data:`DOF_NAMES`) of a partition spec such as ``"head+upper_arms"``.

    Terms joined by ``+`` are group names of :data:`DOF_GROUPS` or single DOF names of
    :data:`DOF_NAMES` (``psi_t``, ``root_z``, ...).
    """
    dofs: set[int] = set()
    for term in str(spec).split("+"):
        name = term.strip()
        if name in DOF_GROUPS:
            dofs.update(DOF_GROUPS[name])
        elif name in DOF_NAMES:
            dofs.add(DOF_NAMES.index(name))
        else:
            raise ConfigError(
                f"partition {spec!r}: unknown term {name!r}; use groups {', '.join(DOF_GROUPS)} or DOF names "
                f"{', '.join(DOF_NAMES)}, joined by '+'"
            )
    return np.array(sorted(dofs), dtype=np.int64)


@dataclass(frozen=True)
class PAPFConfig:
    """Settings of the PAPF baseline (§4.3: 4 layers, 200 particles per layer for the 13-DOF model).

    ``partitions``: one spec per layer (:func:`parse_partition`), first layer first.
    ``survival_rate``: α_m, the effective-sample-size fraction each layer's β_m is set to.
    ``diffusion_scale``: per layer, the factor on the motion noise's standard deviation.
    ``estimate``: "mean" (weighted mean of the last layer, Deutscher & Reid) or "best" (most likely particle).
    ``seed``: frame f draws from ``numpy.random.default_rng([seed, f])``.
    """

    layers: int = field(default=4, metadata=meta(min=1, max=100))
    particles: int = field(default=200, metadata=meta(min=2, max=1_000_000))
    partitions: tuple[str, ...] = DEFAULT_PARTITIONS
    survival_rate: float = field(default=0.5, metadata=meta(min=0.01, max=0.99))
    diffusion_scale: tuple[float, ...] = field(default=DEFAULT_DIFFUSION_SCALE, metadata=meta(min=0.0, max=100.0))
    estimate: str = field(default="mean", metadata=meta(choices=("mean", "best")))
    seed: int = field(default=0, metadata=meta(min=0, max=2**63 - 1))

    def __post_init__(self) -> None:
        if len(self.partitions) != self.layers or len(self.diffusion_scale) != self.layers:
            raise ConfigError(
                f"PAPF: {self.layers} layers need one partition and one diffusion_scale per layer; got "
                f"{len(self.partitions)} partitions and {len(self.diffusion_scale)} diffusion scales"
            )
        covered = set()
        for spec in self.partitions:
            covered.update(parse_partition(spec).tolist())
        missing = [DOF_NAMES[i] for i in range(N_DOF) if i not in covered]
        if missing:
            raise ConfigError(
                f"PAPF partitions {list(self.partitions)} never diffuse {', '.join(missing)}; every DOF must be in "
                "at least one layer's partition (add 'all' as the last layer)"
            )
        if not 0.0 < self.survival_rate < 1.0:
            raise ConfigError(f"PAPF survival_rate must lie in (0, 1), got {self.survival_rate}")
        if any(not s >= 0.0 for s in self.diffusion_scale):
            raise ConfigError(f"PAPF diffusion_scale values must be >= 0, got {list(self.diffusion_scale)}")
        if self.particles < 2 or self.layers < 1:
            raise ConfigError(f"PAPF needs layers >= 1 and particles >= 2, got {self.layers}, {self.particles}")
        if self.estimate not in ("mean", "best"):
            raise ConfigError(f"PAPF estimate must be 'mean' or 'best', got {self.estimate!r}")

    def partition_dofs(self) -> tuple[np.ndarray, ...]:
        """Per layer the DOF indices it diffuses."""
        return tuple(parse_partition(s) for s in self.partitions)

    def to_dict(self) -> dict:
        return to_table(self)


def load_papf_config(path) -> PAPFConfig:
    """A :class:`PAPFConfig` from a TOML file whose keys are its fields; None gives the defaults (§4.3)."""
    if path is None:
        return PAPFConfig()
    return papf_config_from_dict(read_toml(path), str(path))


def papf_config_from_dict(table: dict, source: str) -> PAPFConfig:
    """A :class:`PAPFConfig` from a TOML table (unknown keys, wrong types, bad ranges are ConfigErrors)."""
    try:
        return from_table(PAPFConfig, table, source)
    except ConfigError as exc:
        if str(exc).startswith(source):
            raise
        raise ConfigError(f"{source}: {exc}") from None


# ----------------------------------------------------------------------------- motion covariance
def _wrap(angles: np.ndarray) -> np.ndarray:
    return (angles + np.pi) % (2.0 * np.pi) - np.pi


def motion_steps(motion: Iterable, frame_rate: float) -> np.ndarray:
    """(K, 16) frame-to-frame changes (Δπ rad wrapped to [-π, π), Δx m) of motion at ``frame_rate`` (fps).

    ``motion``: :class:`MotionClip` objects (resampled to ``frame_rate`` when theirs differs) and/or
    ``(poses (F, 13) rad, roots (F, 3) m)`` pairs taken to be at ``frame_rate`` already.
    """
    if not frame_rate > 0:
        raise MvposeError(f"frame_rate must be > 0 frames per second, got {frame_rate}")
    steps = []
    for i, src in enumerate(motion):
        if isinstance(src, MotionClip):
            same = abs(src.frame_rate - frame_rate) <= 1e-4 * frame_rate  # BVH "0.0333333" is 30 fps
            clip = src if same else resample(src, frame_rate)
            poses, roots = clip.poses, clip.roots
        else:
            if isinstance(src, np.ndarray) and src.ndim == 3 and src.shape[1:] == (8, 3):
                raise MvposeError(
                    f"motion[{i}] is a keypoint track (F, 8, 3): keypoints carry no joint angles, and the PAPF "
                    "diffuses (π, x); pass MotionClips (e.g. mvpose.models.transition_model.table_clips of a "
                    "ground-truth table, or retargeted BVH takes) or (poses, roots) pairs"
                )
            try:
                poses, roots = src
            except (TypeError, ValueError):
                raise MvposeError(
                    f"motion[{i}] must be a MotionClip or a (poses (F, 13), roots (F, 3)) pair, "
                    f"got {type(src).__name__}"
                ) from None
            poses = np.asarray(poses, dtype=np.float64)
            roots = np.asarray(roots, dtype=np.float64)
            if poses.ndim != 2 or poses.shape[1] != N_ANGLES or roots.shape != (poses.shape[0], 3):
                raise MvposeError(
                    f"motion[{i}]: poses must be (F, 13) rad and roots (F, 3) m; got {poses.shape}, {roots.shape}"
                )
        state = np.column_stack([poses, roots])
        if state.shape[0] < 2:
            continue
        d = np.diff(state, axis=0)
        d[:, :N_ANGLES] = _wrap(d[:, :N_ANGLES])
        steps.append(d)
    return np.concatenate(steps) if steps else np.zeros((0, N_DOF))


def diffusion_covariance_from_motion(
    motion: Iterable, frame_rate: float, *, max_angle_step_deg: float = DEFAULT_MAX_ANGLE_STEP_DEG
) -> np.ndarray:
    """(16, 16) covariance P of the PAPF's random walk: the second moment of frame-to-frame changes in motion.

    P = (1/K) Σ_k d_k d_kᵀ over the K consecutive-frame changes d = (Δπ, Δx) of all
    clips at ``frame_rate`` (:func:`motion_steps`; angle changes wrapped), about zero
    rather than their mean, since the walk has zero mean and a drift (a turn, a walk)
    must be covered by its spread.  Units: rad² for angles, m² for the root, rad·m
    across.  Pairs with any |Δ angle| > ``max_angle_step_deg`` are left out (IK flips).
    """
    d = motion_steps(motion, frame_rate)
    if not max_angle_step_deg > 0:
        raise MvposeError(f"max_angle_step_deg must be > 0, got {max_angle_step_deg}")
    keep = np.all(np.abs(d[:, :N_ANGLES]) <= np.radians(max_angle_step_deg), axis=1)
    d = d[keep]
    if d.shape[0] == 0:
        raise MvposeError(
            "no motion to estimate the PAPF diffusion covariance from: the clips hold no pair of consecutive "
            "frames (within the angle-step limit); pass longer clips"
        )
    return d.T @ d / d.shape[0]


@lru_cache(maxsize=8)
def _default_covariance(frame_rate: float) -> np.ndarray:
    from mvpose.motion.procedural import generate_motion

    clips = [generate_motion(s, DEFAULT_MOTION_SECONDS, frame_rate) for s in DEFAULT_MOTION_SEEDS]
    cov = diffusion_covariance_from_motion(clips, frame_rate)
    cov.setflags(write=False)
    return cov


def default_diffusion_covariance(frame_rate: float) -> np.ndarray:
    """The built-in P at ``frame_rate`` (fps): :func:`diffusion_covariance_from_motion` of procedural motion.

    The clips are :func:`mvpose.motion.procedural.generate_motion` with seeds
    :data:`DEFAULT_MOTION_SEEDS`, :data:`DEFAULT_MOTION_SECONDS` s each, its default activity mix
    (gestures, waves, points, reaches, walks, turns) — deterministic, no data needed.
    """
    if not frame_rate > 0:
        raise MvposeError(f"frame_rate must be > 0 frames per second, got {frame_rate}")
    return _default_covariance(float(frame_rate)).copy()


def as_covariance(covariance) -> np.ndarray:
    """(16, 16) symmetric PSD covariance from a (16, 16) matrix or (16,) per-DOF standard deviations."""
    c = np.asarray(covariance, dtype=np.float64)
    if c.shape == (N_DOF,):
        if not (np.isfinite(c).all() and (c >= 0).all()):
            raise MvposeError("per-DOF diffusion sigmas must be finite and >= 0 (rad for angles, m for the root)")
        return np.diag(c * c)
    if c.shape != (N_DOF, N_DOF) or not np.isfinite(c).all():
        raise MvposeError(f"the diffusion covariance must be (16, 16) or (16,) sigmas; got shape {c.shape}")
    c = 0.5 * (c + c.T)
    if np.linalg.eigvalsh(c).min() < -1e-9 * max(1.0, float(np.abs(c).max())):
        raise MvposeError("the diffusion covariance is not positive semi-definite")
    return c


def _sqrt_psd(c: np.ndarray) -> np.ndarray:
    """L with L Lᵀ = c for a symmetric PSD c (eigen-decomposition: singular blocks allowed)."""
    w, v = np.linalg.eigh(c)
    return v * np.sqrt(np.clip(w, 0.0, None))[None, :]


# ----------------------------------------------------------------------------- annealing pieces
def survival_rate(weights: np.ndarray) -> float:
    """α = (Σ w)² / (N Σ w²): the effective sample size over N (Deutscher & Reid's particle survival rate)."""
    w = np.asarray(weights, dtype=np.float64)
    s2 = float(np.dot(w, w))
    return float(w.sum() ** 2 / (w.size * s2)) if s2 > 0 else 0.0


def annealing_exponent(log_likelihood, target_survival: float) -> tuple[float, np.ndarray, float]:
    """(β, normalised weights ∝ p^β, achieved survival rate) with β ≥ 0 giving ``target_survival``.

    The survival rate of exp(β ℓ) falls monotonically from its value at β = 0 towards
    (number of maxima)/N as β grows (d log ESS / dβ = 2 (E_β ℓ − E_2β ℓ) ≤ 0), so β is
    found by bisection on log β.  Non-finite ℓ get weight 0; when every finite ℓ is equal
    (no information) the weights are uniform over them and β = 0.
    """
    ll = np.asarray(log_likelihood, dtype=np.float64).reshape(-1)
    n = ll.size
    finite = np.isfinite(ll)
    if not finite.any():
        return 0.0, np.full(n, 1.0 / n), 1.0
    z = np.where(finite, ll - ll[finite].max(), -np.inf)
    spread = float(-z[finite].min())
    if spread == 0.0:
        w = finite / finite.sum()
        return 0.0, w, survival_rate(w)

    zf = z[finite]

    def tilted(beta: float) -> np.ndarray:
        w = np.zeros(n)
        w[finite] = np.exp(beta * zf)  # 0 · (−inf) would be NaN: non-finite entries stay 0
        return w

    def rate(beta: float) -> float:
        return survival_rate(tilted(beta))

    if rate(0.0) <= target_survival:
        beta = 0.0
    else:
        lo, hi = 0.0, 1.0 / spread
        cap = 1e12 / spread
        while rate(hi) > target_survival and hi < cap:
            lo, hi = hi, 4.0 * hi
        for _ in range(80):  # bisection (geometric once lo > 0)
            mid = 0.5 * (lo + hi) if lo == 0.0 else float(np.sqrt(lo * hi))
            if rate(mid) > target_survival:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-9 * hi:
                break
        beta = hi
    w = tilted(beta)
    w /= w.sum()
    return float(beta), w, survival_rate(w)


def systematic_resample(weights, rng: np.random.Generator) -> np.ndarray:
    """(N,) parent indices by systematic resampling: one uniform offset, N evenly spaced pointers.

    Each particle i is drawn floor(N w_i) or ceil(N w_i) times (lowest variance of the usual schemes).
    """
    w = np.asarray(weights, dtype=np.float64)
    n = w.size
    c = np.cumsum(w)
    c /= c[-1]
    pointers = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(c, pointers, side="right"), n - 1)


def diffuse(states, dofs, noise_sqrt, rng: np.random.Generator, lower, upper) -> np.ndarray:
    """States (N, 16) with N(0, L Lᵀ) noise added to the columns ``dofs`` (L = ``noise_sqrt``, (k, k)), clipped.

    The other columns are returned unchanged; every column is clipped to [lower, upper] (16,).
    """
    s = np.array(states, dtype=np.float64, copy=True)
    dofs = np.asarray(dofs, dtype=np.int64)
    if dofs.size:
        # einsum, not BLAS: its summation order does not depend on the thread count, so runs are bit-exact.
        s[:, dofs] += np.einsum("nk,jk->nj", rng.standard_normal((s.shape[0], dofs.size)), np.asarray(noise_sqrt))
    return np.clip(s, lower, upper)


# ----------------------------------------------------------------------------- the tracker
@dataclass(frozen=True, eq=False)
class LayerRecord:
    """One annealing layer of one frame.

    dofs : the partition's DOF indices; states : (N, 16) particles after the layer's diffusion;
    log_likelihood : (N,) their log p(O | π, x); beta : β_m; survival : achieved α_m;
    weights : (N,) normalised p^β_m.
    """

    dofs: np.ndarray
    states: np.ndarray
    log_likelihood: np.ndarray
    beta: float
    survival: float
    weights: np.ndarray


@dataclass(frozen=True, eq=False)
class StepResult:
    """Estimate and diagnostics of one :meth:`PAPFTracker.step` (or :meth:`PAPFTracker.predict`).

    pose (13,) rad, root (3,) m, log_likelihood of the estimate (NaN after predict);
    spread_cm : mean eq. 7 distance (cm) of the final particles to the estimate, weighted.
    """

    pose: np.ndarray
    root: np.ndarray
    log_likelihood: float
    spread_cm: float
    layers: tuple[LayerRecord, ...] = field(default_factory=tuple)


class PAPFTracker:
    """The PAPF of the module docstring for one subject.

    ``model``: BodyModel (for the eq. 7 spread of the particles); ``config``: :class:`PAPFConfig`;
    ``covariance``: (16, 16) P or (16,) per-DOF sigmas (rad, m), per frame, e.g. from
    :func:`diffusion_covariance_from_motion`.  Call :meth:`initialise` (or :meth:`set_state`), then
    :meth:`step` once per frame.  After a step, :attr:`states` (N, 16), :attr:`weights` (N,) and
    :attr:`log_likelihood` (N,) hold the last layer's weighted set ordered by log-likelihood, best first.
    """

    def __init__(self, model: BodyModel, config: PAPFConfig, covariance, *, lower=None, upper=None):
        self.model = model
        self.config = config
        self.covariance = as_covariance(covariance)
        self.lower = np.concatenate([ANGLE_BOUNDS[:, 0], np.full(3, -np.inf)]) if lower is None else np.asarray(lower)
        self.upper = np.concatenate([ANGLE_BOUNDS[:, 1], np.full(3, np.inf)]) if upper is None else np.asarray(upper)
        if self.lower.shape != (N_DOF,) or self.upper.shape != (N_DOF,) or np.any(self.lower > self.upper):
            raise MvposeError("PAPF bounds must be (16,) arrays with lower <= upper")
        self.partitions = config.partition_dofs()
        self._noise = tuple(
            scale * _sqrt_psd(self.covariance[np.ix_(d, d)])
            for d, scale in zip(self.partitions, config.diffusion_scale, strict=True)
        )
        self._full_noise = _sqrt_psd(self.covariance)
        self.states: np.ndarray | None = None
        self.weights: np.ndarray | None = None
        self.log_likelihood: np.ndarray | None = None
        self.estimate: tuple[np.ndarray, np.ndarray] | None = None
        self.last_step: StepResult | None = None

    def initialise(self, pose, root) -> None:
        """Every particle at (π, x) (the ground truth of the first frame in §4.3), equal weights."""
        s = np.concatenate([np.asarray(pose, np.float64).reshape(N_ANGLES), np.asarray(root, np.float64).reshape(3)])
        if not np.isfinite(s).all():
            raise MvposeError("PAPF initial pose and root must be finite")
        n = self.config.particles
        self.set_state(np.repeat(s[None], n, axis=0), np.full(n, 1.0 / n), np.full(n, np.nan), s[:N_ANGLES], s[13:])

    def set_state(self, states, weights, log_likelihood, pose, root) -> None:
        """Restore a weighted particle set (N, 16), (N,), (N,) and the last estimate (for a resumed run)."""
        s = np.ascontiguousarray(states, dtype=np.float64)
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        n = self.config.particles
        if s.shape != (n, N_DOF) or w.shape != (n,) or not np.isfinite(s).all() or not (w >= 0).all():
            raise MvposeError(
                f"PAPF state must be {n} finite particles (N, 16) with weights >= 0; got {s.shape}, {w.shape}"
            )
        if not w.sum() > 0:
            raise MvposeError("PAPF particle weights sum to 0")
        # Stored weights are normalised already; dividing again could move the last bit and the resampling.
        self.states, self.weights = s, (w if abs(w.sum() - 1.0) <= 1e-12 else w / w.sum())
        self.log_likelihood = np.asarray(log_likelihood, dtype=np.float64).reshape(n)
        self.estimate = (np.asarray(pose, np.float64).reshape(N_ANGLES), np.asarray(root, np.float64).reshape(3))

    def _check_ready(self) -> None:
        if self.states is None:
            raise MvposeError("PAPFTracker: call initialise(pose, root) before step()")

    def _spread_cm(self, pose, root) -> float:
        kp = body_keypoints(self.model, self.states[:, :N_ANGLES], self.states[:, 13:])
        ref = body_keypoints(self.model, pose, root)[0]
        d = 100.0 * np.linalg.norm(kp - ref, axis=2).mean(axis=1)
        return float(np.dot(self.weights, d))

    def step(self, log_likelihood_fn: LogLikelihoodFn, rng: np.random.Generator):
        """One frame: the M annealing layers; returns (pose (13,), root (3,), log_likelihood) of the estimate.

        ``log_likelihood_fn(poses (N, 13), roots (N, 3)) -> (N,)`` is log p(O | π, x) of this
        frame (eq. 9); it is called once per layer with N = ``config.particles``, and once
        more on the weighted mean when ``config.estimate == "mean"``.  The layers are kept in
        :attr:`last_step` (a :class:`StepResult`).
        """
        self._check_ready()
        states, weights = self.states, self.weights
        n = states.shape[0]
        records = []
        for dofs, noise in zip(self.partitions, self._noise, strict=True):
            states = states[systematic_resample(weights, rng)]
            states = diffuse(states, dofs, noise, rng, self.lower, self.upper)
            ll = np.asarray(log_likelihood_fn(states[:, :N_ANGLES].copy(), states[:, 13:].copy()), dtype=np.float64)
            if ll.shape != (n,):
                raise MvposeError(f"log_likelihood_fn must return ({n},) values, got shape {ll.shape}")
            ll = np.where(np.isnan(ll), -np.inf, ll)
            beta, weights, alpha = annealing_exponent(ll, self.config.survival_rate)
            records.append(LayerRecord(dofs, states, ll, beta, alpha, weights))
        # Best first: a fixed order of the carried set makes a resumed run draw what an uninterrupted one would.
        order = np.argsort(-ll, kind="stable")
        self.states, self.weights, self.log_likelihood = states[order], weights[order], ll[order]
        if self.config.estimate == "best":
            pose, root, est_ll = self.states[0, :N_ANGLES].copy(), self.states[0, 13:].copy(), float(ll[order[0]])
        else:
            mean = np.einsum("n,nd->d", self.weights, self.states)
            pose, root = mean[:N_ANGLES], mean[13:]
            est_ll = float(np.asarray(log_likelihood_fn(pose[None].copy(), root[None].copy()), np.float64)[0])
        self.estimate = (pose, root)
        self.last_step = StepResult(pose, root, est_ll, self._spread_cm(pose, root), tuple(records))
        return pose, root, est_ll

    def predict(self, rng: np.random.Generator):
        """A frame without observation: resample, diffuse every DOF by P, equal weights; (pose, root, NaN).

        The estimate is the mean of the predicted set (the filter's prior for the frame).
        """
        self._check_ready()
        n = self.states.shape[0]
        states = self.states[systematic_resample(self.weights, rng)]
        states = diffuse(states, np.arange(N_DOF), self._full_noise, rng, self.lower, self.upper)
        self.states, self.weights, self.log_likelihood = states, np.full(n, 1.0 / n), np.full(n, np.nan)
        mean = states.mean(axis=0)
        pose, root = mean[:N_ANGLES], mean[13:]
        self.estimate = (pose, root)
        self.last_step = StepResult(pose, root, float("nan"), self._spread_cm(pose, root), ())
        return pose, root, float("nan")


__all__ = [
    "DEFAULT_PARTITIONS",
    "DOF_GROUPS",
    "DOF_NAMES",
    "LayerRecord",
    "PAPFConfig",
    "PAPFTracker",
    "StepResult",
    "annealing_exponent",
    "as_covariance",
    "default_diffusion_covariance",
    "diffuse",
    "diffusion_covariance_from_motion",
    "load_papf_config",
    "motion_steps",
    "papf_config_from_dict",
    "parse_partition",
    "survival_rate",
    "systematic_resample",
]
