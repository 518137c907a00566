"""Subject body-shape adaptation from silhouettes: a few scale factors of the generic body fitted to calibration frames.

The paper estimates every subject with one generic body (§3.2) and names the adaptation of that body to the
person as future work (§5: "more accurate likelihood estimation"); for the smaller HumanEva subject S1 it
adjusted the model by hand (§4.3).  Here the adaptation is automatic and uses the silhouettes alone: five
scale factors of the generic body (:class:`BodyScales`, all 1 for the generic body) are chosen to minimise
the summed eq. 9 chamfer distance of a set of calibration frames,

    E(s) = mean over frames f of  min over hypotheses k of  mean over cameras c of  O_c(π_fk(s), x_fk(s); s)  (px)

where (π_fk, x_fk) are the best K hypotheses of frame f of a first pass with the generic body, each refined
by the local optimisation of §3.6.3 (eqs. 10–15) *with the candidate body* s before it is scored, so that
the poses follow the shape; O_c is eq. 9's bi-directional chamfer distance in library pixels
(:func:`~mvpose.estimate.rendering_verification.verify_by_rendering`, the mesh built from the candidate
body).  Both halves of the chamfer count (rendered → image and image → rendered), so a body too small for the
silhouette is punished as much as one too large.  Each evaluation starts the optimisation from the same
first-pass hypotheses, so E is a deterministic function of s.

The scale factors (unitless, 1 is the generic body; frames and names of docs/body_model.md):

* ``torso_length``: the torso superquadric's long axis a3, its upper end kept in place (the lower end moves
  down by 2 (L − 1) a3): the silhouette above h_torso holds the hips and thighs, which the generic torso does
  not reach; it is searched first, since searched after ``torso_size`` the whole trunk grew to cover them;
* ``torso_size``: the trunk's lengths: the joint offsets (neck base, head pivot, shoulders) and every length
  of the torso, neck and head superquadrics (a1, a2, a3, centre);
* ``shoulder_width``: the shoulder joints' distance from the spine (the y of ``joints.left_shoulder``);
* ``arm_length``: the upper and lower arm lengths and the long axis (a3) and centre of the upper arm, lower
  arm and hand;
* ``girth``: the cross-section (a1, a2) of the torso, neck, upper and lower arms and hands.

The search (:func:`fit_body`) is derivative-free and bounded: E is piecewise smooth at best (the
optimisation's descent, the rim vertices and the rasterised edges all jump), so each sweep visits the factors
in turn, evaluates a small grid over the factor's current bracket, and refines around the best grid point by
golden-section search; each sweep ends with a pattern move (the sweep's step repeated once, Hooke–Jeeves),
and later sweeps halve the brackets around the current best.  Shoulder width and arm length are coupled (a
wider shoulder and a shorter arm reach the same hand) and E has a valley along each of them, so the first
sweep searches the two on a joint grid (:data:`COUPLED`): one factor at a time, the rig-check's fit stopped
at shoulders 1.03 and arms 1.30 (E 1.44 px) where shoulders 0.72 and arms 0.70 gave 1.32 px.  Evaluations
are cached, and the best s ever evaluated is the result (never a worse body than the generic one when 1 lies
in the bounds).

The exemplar library stays the generic body's (its tree of silhouettes is rendered from it); the adapted
body is for eq. 9, eq. 10 and the output keypoints (:meth:`SingleFramePipeline.use_body`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mvpose.body.body_model import BodyModel, body_model_from_dict
from mvpose.config.schema import to_table
from mvpose.config.toml_writer import toml_text
from mvpose.errors import MvposeError
from mvpose.estimate.estimate_config import BodyAdaptationConfig

#: Factors the first sweep of :func:`fit_body` searches together, on a joint grid (both must be free).
COUPLED: tuple[str, str] = ("shoulder_width", "arm_length")
#: The scale factors of :class:`BodyScales`, in the order the search visits them.
PARAMETERS: tuple[str, ...] = ("torso_length", "torso_size", "shoulder_width", "arm_length", "girth")
#: The parts whose cross-section ``girth`` scales (the head keeps its shape).
_GIRTH_PARTS = ("torso", "neck", "upper_arm", "lower_arm", "hand")
_ARM_PARTS = ("upper_arm", "lower_arm", "hand")
_PARTS = ("torso", "neck", "head", "upper_arm", "lower_arm", "hand")


@dataclass(frozen=True)
class BodyScales:
    """Scale factors of the generic body (unitless; 1 everywhere is the generic body).  See the module docstring."""

    torso_length: float = 1.0
    torso_size: float = 1.0
    shoulder_width: float = 1.0
    arm_length: float = 1.0
    girth: float = 1.0

    def as_tuple(self) -> tuple[float, ...]:
        return tuple(float(getattr(self, p)) for p in PARAMETERS)

    @classmethod
    def from_tuple(cls, values: Sequence[float]) -> BodyScales:
        return cls(**{p: float(v) for p, v in zip(PARAMETERS, values, strict=True)})


def scaled_body(model: BodyModel, scales: BodyScales, name: str | None = None) -> BodyModel:
    """``model`` with the scale factors ``scales`` applied (module docstring); ``name`` names the new body.

    Every length is in metres as in the body TOML; the result is validated like a loaded body file (a factor
    that makes a dimension leave the loader's range raises :class:`~mvpose.errors.ConfigError`).
    """
    t, w = float(scales.torso_size), float(scales.shoulder_width)
    a, g = float(scales.arm_length), float(scales.girth)
    table = to_table(model.spec)
    j = table["joints"]
    for key in ("neck_base", "head_pivot", "left_shoulder"):
        j[key] = [t * float(v) for v in j[key]]
    j["left_shoulder"][1] *= w
    for key in ("upper_arm_length", "lower_arm_length"):
        j[key] = a * float(j[key])
    for part in _PARTS:
        p = table[part]
        k = a if part in _ARM_PARTS else t
        if part in _ARM_PARTS:
            p["a3"] = a * float(p["a3"])
            p["centre"] = [float(v) for v in p["centre"][:2]] + [a * float(p["centre"][2])]
        else:
            for key in ("a1", "a2", "a3"):
                p[key] = k * float(p[key])
            p["centre"] = [k * float(v) for v in p["centre"]]
        if part == "torso":
            # The upper end stays, the lower one moves: a3 * L, the centre lowered by (L - 1) a3.
            extra = (float(scales.torso_length) - 1.0) * float(p["a3"])
            p["a3"] = float(p["a3"]) + extra
            p["centre"][2] = float(p["centre"][2]) - extra
        if part in _GIRTH_PARTS:
            p["a1"] = g * float(p["a1"])
            p["a2"] = g * float(p["a2"])
    if name is not None:
        table["name"] = name
    return body_model_from_dict(table, f"{model.name} scaled by {scales}")


def body_dimensions(model: BodyModel) -> dict[str, float]:
    """The dimensions a reader compares bodies by (m): shoulder joint distance, upper arm, forearm, torso centre
    to shoulder midpoint (height of the shoulder joints above the root)."""
    j = model.spec.joints
    return {
        "shoulder_distance_m": 2.0 * abs(float(j.left_shoulder[1])),
        "upper_arm_m": float(j.upper_arm_length),
        "forearm_m": float(j.lower_arm_length),
        "torso_centre_to_shoulders_m": float(j.left_shoulder[2]),
    }


def body_toml_text(model: BodyModel, comment: str = "") -> str:
    """The body TOML of ``model`` (what :func:`~mvpose.body.body_model.load_body_model` reads), with ``comment``
    lines at the top."""
    head = "".join(f"# {line}\n" if line else "#\n" for line in comment.splitlines())
    return head + toml_text(to_table(model.spec))


def write_body_toml(path: str | Path, model: BodyModel, comment: str = "") -> Path:
    """Write :func:`body_toml_text` to ``path`` (whole, via a temporary file)."""
    from mvpose.atomic_files import write_text_atomic

    return write_text_atomic(Path(path), body_toml_text(model, comment))


@dataclass(frozen=True, eq=False)
class CalibrationFrame:
    """One calibration frame: its library-scale features and the hypotheses the fit starts from.

    features : per camera that sees the subject the CameraFeatures of pre-processing
    (:attr:`~mvpose.estimate.single_frame.PreparedFrame.features_in_view`: edges, DT, roi, the library-scale
    camera); pose (K, 13) rad and root (K, 3) world m: the frame's best hypotheses of the first pass.
    """

    frame: int
    features: list
    pose: np.ndarray
    root: np.ndarray


def calibration_hypotheses(pose, root, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` best of a frame's ranked hypotheses (pose (N, 13) rad, root (N, 3) m), plus the best one that
    faces the other way (:func:`~mvpose.estimate.facing_twins.other_facing`) when it is not among them: the fit
    must not decide the shape from one facing alone, since the body's shape is what tells the facings apart."""
    from mvpose.estimate.facing_twins import other_facing

    p = np.asarray(pose, np.float64).reshape(-1, 13)
    r = np.asarray(root, np.float64).reshape(-1, 3)
    sel = list(range(min(int(k), len(p))))
    if sel:
        away = np.flatnonzero(other_facing(p[0], p))
        if away.size and away[0] >= len(sel):
            sel.append(int(away[0]))
    return p[sel].copy(), r[sel].copy()


def calibration_frame_indices(frames: range, n_frames: int, stride: int) -> list[int]:
    """The calibration frames of a run over ``frames``: ``n_frames`` of them, ``stride`` apart, from the first."""
    if int(n_frames) < 1 or int(stride) < 1:
        raise ValueError(f"need n_frames >= 1 and stride >= 1, got {n_frames} and {stride}")
    return list(frames[:: int(stride)][: int(n_frames)])


def collect_calibration_frames(pipeline, seq, indices: Sequence[int], k: int, progress=None) -> list[CalibrationFrame]:
    """The first pass: run ``pipeline`` (a fresh :class:`~mvpose.estimate.single_frame.SingleFramePipeline`, with
    the body the fit starts from) over ``seq`` up to the last of ``indices`` and keep, of each of those frames
    that finds the subject, its features and :func:`calibration_hypotheses` of its ranked poses (the single-frame
    cascade, §3.3–3.6.3: no predictions, no texture).  Every frame up to the last is pre-processed, in order
    (the background models carry over); only ``indices`` run the cascade.  ``progress(i, n)`` after each frame.
    """
    out = []
    for f, images, pre in _prepared(pipeline, seq, {int(f) for f in indices}, progress):
        r = pipeline.process(f, images, prepared=pre)
        if r.found and len(r.score) and pipeline.last_features:
            pose, root = calibration_hypotheses(r.pose, r.root, k)
            out.append(CalibrationFrame(f, list(pipeline.last_features), pose, root))
    return out


def _prepared(pipeline, seq, wanted: set[int], progress=None):
    """(frame, images, prepared) of the ``wanted`` frames, every frame from ``seq``'s first to the last wanted
    one pre-processed by ``pipeline`` in order (no detections); ``progress(i, n)`` after each frame."""
    if not wanted:
        return
    first, last = int(seq.frames.start), max(wanted)
    for i, (f, images) in enumerate(seq.iter_frames(first, last + 1)):
        pre = pipeline.prepare(f, images, detect=False)
        if f in wanted:
            yield f, images, pre
        if progress is not None:
            progress(i + 1, last + 1 - first)


def raised_arm_frames(
    table, n_frames: int, raised_wrist_m: float = 0.0, wrists: int = 2, min_gap: int = 1
) -> list[int]:
    """The calibration frames of a tracked first pass: ``n_frames`` of ``table``'s frames (a
    :class:`~mvpose.sequence.pose_table.PoseTable`), evenly spread over those where ``wrists`` wrists (1: either,
    2: both) are at least ``raised_wrist_m`` (m, world z) above the torso centre and each at least ``min_gap``
    frames after the one before (taken in order from the first); all of them when there are fewer."""
    if wrists not in (1, 2):
        raise ValueError(f"wrists must be 1 or 2, got {wrists!r}")
    kp = np.asarray(table.keypoints, dtype=np.float64)
    frames = np.asarray(table.frame).astype(int)
    if not len(frames):
        return []
    # Keypoint order of eq. 7: torso centre 0, left wrist 4, right wrist 7.
    both = np.stack([kp[:, 4, 2], kp[:, 7, 2]], axis=1)
    raise_m = (both.max(axis=1) if wrists == 1 else both.min(axis=1)) - kp[:, 0, 2]
    ok = []
    for i in np.flatnonzero(np.isfinite(raise_m) & (raise_m >= float(raised_wrist_m))):
        if not ok or frames[i] - frames[ok[-1]] >= int(min_gap):
            ok.append(int(i))
    if len(ok) <= int(n_frames):
        return [int(frames[i]) for i in ok]
    pick = np.unique(np.round(np.linspace(0, len(ok) - 1, int(n_frames))).astype(int))
    return [int(frames[ok[i]]) for i in pick]


def tracked_calibration_frames(pipeline, seq, indices: Sequence[int], table, progress=None) -> list[CalibrationFrame]:
    """Calibration frames whose hypotheses come from a tracked first pass (``first_pass = "tracked"``).

    ``table`` : the :class:`~mvpose.sequence.pose_table.PoseTable` of a run of the whole system with the body
    the fit starts from over ``seq``'s first frame up to the last of ``indices`` (its best trajectory, §3.7).
    Each frame of ``indices`` that the table holds and whose subject pre-processing finds gets two hypotheses:
    the trajectory's pose and its front/back twin (:func:`~mvpose.estimate.facing_twins.twin_poses`; the fit must
    not decide the shape from one facing alone, and the arm search of the objective gives the twin arms of its
    own).  ``pipeline`` (a fresh pass) pre-processes every frame up to the last, in order, for the features
    (the background models carry over, so they are the first pass's own); ``progress(i, n)`` after each frame.
    """
    from mvpose.estimate.facing_twins import twin_poses

    row = {int(f): i for i, f in enumerate(np.asarray(table.frame))}
    out = []
    for f, _images, pre in _prepared(pipeline, seq, {int(f) for f in indices if int(f) in row}, progress):
        pose = np.asarray(table.pose[row[f]], np.float64).reshape(1, 13)
        root = np.asarray(table.root[row[f]], np.float64).reshape(1, 3)
        if pre.features_in_view and np.isfinite(pose).all() and np.isfinite(root).all():
            out.append(CalibrationFrame(f, list(pre.features_in_view), np.concatenate([pose, twin_poses(pose)]),
                                        np.concatenate([root, root])))  # fmt: skip
    return out


@dataclass(frozen=True, eq=False)
class BodyFit:
    """The outcome of :func:`fit_body`.

    model : the adapted body; scales : its factors (``fitted_scales`` with the factors the settings do not
    ``apply`` set to 1, all of them 1 when the gain was not significant); fitted_scales : the factors the search
    found; significance : :func:`gain_significance` of the per-frame gain over the generic body;
    chamfer_start_px / chamfer_end_px : E (module docstring, px at the library scale) of the generic body
    (factors 1, clipped into the bounds) and of the fitted one; per_frame_start_px / per_frame_end_px : (F,) each
    frame's term of E; frames : the calibration frames;
    n_evaluations : evaluations of E; seconds : wall time; trace : (scales tuple, E) of every evaluation in order.
    """

    model: BodyModel
    scales: BodyScales
    fitted_scales: BodyScales
    significance: dict
    chamfer_start_px: float
    chamfer_end_px: float
    per_frame_start_px: np.ndarray
    per_frame_end_px: np.ndarray
    frames: tuple[int, ...]
    n_evaluations: int
    seconds: float
    trace: tuple[tuple[tuple[float, ...], float], ...]

    def to_record(self) -> dict:
        """JSON-able figures of the fit (run.json's ``body``)."""
        return {
            "scales": {p: float(v) for p, v in zip(PARAMETERS, self.scales.as_tuple(), strict=True)},
            "fitted_scales": {p: float(v) for p, v in zip(PARAMETERS, self.fitted_scales.as_tuple(), strict=True)},
            "significance": dict(self.significance),
            "dimensions": body_dimensions(self.model),
            "chamfer_start_px": float(self.chamfer_start_px),
            "chamfer_end_px": float(self.chamfer_end_px),
            "calibration_frames": [int(f) for f in self.frames],
            "n_evaluations": int(self.n_evaluations),
            "seconds": float(self.seconds),
        }


def _verify_options(cascade) -> dict:
    """verify_by_rendering's edge settings as the cascade uses them (single_frame.SingleFramePipeline.process)."""
    options = {"margin_px": None if cascade.rdr_edge_margin_px < 0 else cascade.rdr_edge_margin_px}
    truncate = float(getattr(cascade, "rdr_chamfer_truncation_px", 0.0) or 0.0)
    if truncate > 0:
        options["truncate_px"] = truncate
    return options


class _Objective:
    """E(s) of the module docstring over prepared calibration frames, with a cache of evaluated factors."""

    def __init__(
        self, generic: BodyModel, frames: Sequence[CalibrationFrame], cascade, library_scale, n_threads,
        arm_search: bool = False,
    ):  # fmt: skip
        from mvpose.estimate.single_frame import _full_dt

        self.generic = generic
        self.frames = list(frames)
        self.cascade = cascade
        self.spacing_m = cascade.opt_contour_spacing_px / float(library_scale)
        self.n_threads = int(n_threads)
        self.views = [([cf.camera for cf in fr.features], [_full_dt(cf) for cf in fr.features]) for fr in self.frames]
        self.cache: dict[tuple[float, ...], tuple[float, np.ndarray]] = {}
        self.grids: dict = {}  # the surface grid of each part met so far (ContourSampler.from_params)
        self.trace: list[tuple[tuple[float, ...], float]] = []
        self.options = _verify_options(cascade)
        self.arm_search = bool(arm_search)
        self.progress: Callable[[int], None] | None = None

    def per_frame(self, values: tuple[float, ...]) -> tuple[float, np.ndarray]:
        from mvpose.estimate.arm_search import ArmSearch
        from mvpose.estimate.local_optimisation import optimise_candidates
        from mvpose.estimate.rendering_verification import verify_by_rendering
        from mvpose.render.body_mesh import BodyMesh
        from mvpose.render.rim_vertices import ContourSampler

        key = tuple(round(float(v), 6) for v in values)
        if key in self.cache:
            return self.cache[key]
        body = scaled_body(self.generic, BodyScales.from_tuple(key))
        mesh = BodyMesh.from_model(body, *self.cascade.rdr_mesh_resolution)
        sampler = ContourSampler.from_params(body.sq_params, self.spacing_m, self.grids)
        search = None
        if self.arm_search:
            cas = self.cascade
            search = ArmSearch(body, mesh, cap_px=cas.arm_search_cap_px, keep=cas.arm_search_keep,
                               n_threads=self.n_threads)  # fmt: skip
        terms = np.empty(len(self.frames))
        for i, (fr, (cams, dts)) in enumerate(zip(self.frames, self.views, strict=True)):
            cas = replace(self.cascade, k_pos_ver_rdr_opt=len(fr.pose))
            res = optimise_candidates(body, fr.pose, fr.root, cams, dts, sampler, cas, n_threads=self.n_threads)
            pose = np.array([r.pose for r in res]).reshape(-1, 13)
            root = np.array([r.root for r in res]).reshape(-1, 3)
            if search is not None:
                # Arms placed for this body (torso and head held); the best of them by eq. 9 refined as the
                # cascade refines them (arm_search_optimise), all scored with the optimised hypotheses.
                prop = search.propose(fr.features, pose, root)
                n_ref = min(int(self.cascade.arm_search_optimise), len(prop.pose))
                if n_ref > 0:
                    arm = verify_by_rendering(
                        body, prop.pose, prop.root, None, fr.features, k_keep=n_ref, mesh=mesh,
                        n_threads=self.n_threads, **self.options,
                    )  # fmt: skip
                    refined = optimise_candidates(
                        body, arm.pose, arm.root, cams, dts, sampler, replace(cas, k_pos_ver_rdr_opt=n_ref),
                        n_threads=self.n_threads,
                    )  # fmt: skip
                    pose = np.concatenate([pose, np.array([r.pose for r in refined]).reshape(-1, 13)])
                    root = np.concatenate([root, np.array([r.root for r in refined]).reshape(-1, 3)])
                pose, root = np.concatenate([pose, prop.pose]), np.concatenate([root, prop.root])
            rdr = verify_by_rendering(
                body, pose, root, None, fr.features, k_keep=1, mesh=mesh, n_threads=self.n_threads, **self.options
            )
            terms[i] = float(np.nanmean(rdr.chamfer[rdr.order[0]]))
        value = float(terms.mean())
        self.cache[key] = (value, terms)
        self.trace.append((key, value))
        if self.progress is not None:
            self.progress(len(self.trace))
        return value, terms

    def __call__(self, values: tuple[float, ...]) -> float:
        return self.per_frame(values)[0]


def _golden(f, lo: float, hi: float, tol: float) -> None:
    """Golden-section search of the scalar ``f`` on [lo, hi] down to a bracket of ``tol`` (results via f's cache)."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)


def gain_significance(gains, confidence: float) -> dict:
    """Whether per-frame gains in E (px, > 0: the adapted body explains the frame better) are significant: a
    one-sided paired t-test at ``confidence`` (0 keeps any fit whose mean gain is not negative).

    Returns ``kept`` (bool), ``mean_gain_px``, ``t`` (the statistic; None when it is infinite: every gain the
    same positive value), ``critical`` (Student's t quantile with n − 1 degrees of freedom), ``frames`` (n) and
    ``frames_better`` (gains > 0).
    """
    from scipy import stats

    g = np.asarray(gains, dtype=np.float64).reshape(-1)
    g = g[np.isfinite(g)]
    n = int(g.size)
    mean = float(g.mean()) if n else 0.0
    sd = float(g.std(ddof=1)) if n > 1 else 0.0
    if n > 1 and sd > 0:
        t = mean / (sd / math.sqrt(n))
    else:
        t = math.inf if mean > 0 else (0.0 if mean == 0 else -math.inf)
    critical = float(stats.t.ppf(confidence, n - 1)) if n > 1 and confidence > 0 else 0.0
    kept = mean >= 0 and (confidence <= 0 or (n > 1 and t >= critical))
    return {"kept": bool(kept), "mean_gain_px": mean, "t": float(t) if math.isfinite(t) else None,
            "critical": critical, "frames": n,
            "frames_better": int((g > 0).sum())}  # fmt: skip


def _golden_evaluations(width: float, tol: float) -> int:
    """Evaluations :func:`_golden` makes on a bracket of ``width`` down to ``tol`` (two, then one per step)."""
    g = (math.sqrt(5.0) - 1.0) / 2.0
    return 2 + max(0, math.ceil(math.log(tol / width) / math.log(g))) if width > tol else 2


def expected_evaluations(settings: BodyAdaptationConfig) -> int:
    """At most how many evaluations of E :func:`fit_body` makes with ``settings`` (no cache hits assumed):
    the start, then per sweep each searched factor's grid and golden-section refinement, and the pattern move, and
    last the generic body the significance test compares with."""
    n = 1
    bounds = settings.bounds()
    widths = [bounds[p][1] - bounds[p][0] for p in PARAMETERS]
    joint = _joint_pair(bounds)
    m = int(settings.grid_points)
    for sweep in range(int(settings.sweeps)):
        for i, w in enumerate(widths):
            if sweep == 0 and joint is not None and i in joint:
                n += m * m if i == joint[0] else 0
            elif w > 0:
                n += m + _golden_evaluations(2.0 * w / (m - 1), float(settings.tolerance))
        n += 1
        widths = [w / 2.0 for w in widths]
    return n + 1  # the generic body the fit is tested against


def _joint_pair(bounds: dict[str, tuple[float, float]]) -> tuple[int, int] | None:
    """Indices in :data:`PARAMETERS` of the :data:`COUPLED` factors when both are free, else None."""
    if all(bounds[p][1] > bounds[p][0] for p in COUPLED):
        return PARAMETERS.index(COUPLED[0]), PARAMETERS.index(COUPLED[1])
    return None


def fit_body(
    generic: BodyModel,
    frames: Sequence[CalibrationFrame],
    cascade,
    *,
    library_scale: float,
    settings: BodyAdaptationConfig | None = None,
    n_threads: int = 1,
    name: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> BodyFit:
    """Fit :class:`BodyScales` of ``generic`` to ``frames`` by the bounded derivative-free search of the module
    docstring and return the adapted body with the fit's figures.

    ``cascade`` : the :class:`~mvpose.estimate.estimate_config.CascadeConfig` whose local optimisation
    (opt_* settings) and rendering verification (rdr_* settings) the objective uses; ``library_scale`` px/m of
    the features (the library's exemplar scale: the surface samples of eq. 10 are spaced in its pixels).
    ``settings`` : the search's bounds, sweeps, grid and tolerance (None: the defaults of
    :class:`~mvpose.estimate.estimate_config.BodyAdaptationConfig`).
    ``n_threads`` : threads for the optimisation and the renders (the result does not depend on it).
    ``progress(i, n)`` : after each evaluation of E, with ``n`` :func:`expected_evaluations` (cached points
    make the true count lower; the last call is ``(n, n)``).
    """
    t0 = time.perf_counter()
    settings = settings or BodyAdaptationConfig()
    frames = [fr for fr in frames if len(fr.pose) and len(fr.features)]
    if not frames:
        raise MvposeError(
            "body adaptation: no calibration frame has both features and hypotheses (the subject was not found in "
            "them); choose other calibration frames ([body_adaptation] frames / stride) or turn it off"
        )
    objective = _Objective(generic, frames, cascade, library_scale, n_threads, arm_search=settings.arm_search)
    expected = expected_evaluations(settings)
    if progress is not None:
        objective.progress = lambda n: progress(min(n, expected - 1), expected)
    bounds = [settings.bounds()[p] for p in PARAMETERS]
    if any(lo > hi for lo, hi in bounds):
        raise ValueError(f"body adaptation bounds must be (lowest, highest) with lowest <= highest, got {bounds}")
    current = [min(max(1.0, lo), hi) for lo, hi in bounds]
    start = tuple(current)
    start_value, start_terms = objective.per_frame(start)
    brackets = list(bounds)
    joint = _joint_pair(settings.bounds())
    for sweep in range(int(settings.sweeps)):
        before = list(current)
        for i, (lo, hi) in enumerate(brackets):
            if hi - lo <= 0:
                continue
            if sweep == 0 and joint is not None and i in joint:
                if i == joint[0]:
                    # The coupled pair on a joint grid; the later sweeps refine each factor from its best point.
                    a, b = joint
                    for va in np.linspace(*brackets[a], int(settings.grid_points)):
                        for vb in np.linspace(*brackets[b], int(settings.grid_points)):
                            trial = list(current)
                            trial[a], trial[b] = float(va), float(vb)
                            objective(tuple(trial))
                    current = list(min(objective.cache.items(), key=lambda kv: kv[1][0])[0])
                continue

            def along(v: float, i=i, base=tuple(current)) -> float:
                trial = list(base)
                trial[i] = v
                return objective(tuple(trial))

            grid = np.linspace(lo, hi, int(settings.grid_points))
            values = [along(float(v)) for v in grid]
            j = int(np.argmin(values))
            _golden(along, float(grid[max(j - 1, 0)]), float(grid[min(j + 1, len(grid) - 1)]), settings.tolerance)
            best = min(objective.cache.items(), key=lambda kv: kv[1][0])[0]
            current = list(best)
        # A pattern move (Hooke and Jeeves): the step the sweep made, once more, for coupled factors (a wider
        # shoulder and a shorter arm reach the same wrist) along whose ridge the sweeps advance slowly.
        ahead = tuple(min(max(2 * c - b0, lo), hi) for c, b0, (lo, hi) in zip(current, before, bounds, strict=True))
        objective(ahead)
        current = list(min(objective.cache.items(), key=lambda kv: kv[1][0])[0])
        # The next sweep searches half the bracket around the current best, within the bounds.
        brackets = [
            (max(b[0], c - (h - lo) / 4.0), min(b[1], c + (h - lo) / 4.0))
            for (lo, h), b, c in zip(brackets, bounds, current, strict=True)
        ]
    best_key, (best_value, best_terms) = min(objective.cache.items(), key=lambda kv: kv[1][0])
    fitted = BodyScales.from_tuple(best_key)
    # The factors the main pass does not keep go back to the generic body's.
    kept = [v if p in settings.apply else 1.0 for p, v in zip(PARAMETERS, best_key, strict=True)]
    # The generic body with the fitted factors the main pass leaves out: what the kept factors must beat.
    reference = tuple(1.0 if p in settings.apply else v for p, v in zip(PARAMETERS, best_key, strict=True))
    reference = tuple(min(max(v, lo), hi) for v, (lo, hi) in zip(reference, bounds, strict=True))
    reference_terms = objective.per_frame(reference)[1]
    significance = gain_significance(reference_terms - best_terms, settings.confidence)
    if progress is not None:
        progress(expected, expected)
    if not significance["kept"]:
        kept = [1.0] * len(PARAMETERS)
    scales = BodyScales.from_tuple(kept)
    model = scaled_body(generic, scales, name or f"{generic.name}-adapted")
    return BodyFit(
        model=model,
        scales=scales,
        fitted_scales=fitted,
        significance=significance,
        chamfer_start_px=start_value,
        chamfer_end_px=best_value,
        per_frame_start_px=start_terms,
        per_frame_end_px=best_terms,
        frames=tuple(int(fr.frame) for fr in frames),
        n_evaluations=len(objective.trace),
        seconds=time.perf_counter() - t0,
        trace=tuple(objective.trace),
    )


__all__ = [
    "PARAMETERS",
    "BodyFit",
    "BodyScales",
    "CalibrationFrame",
    "body_dimensions",
    "body_toml_text",
    "calibration_hypotheses",
    "expected_evaluations",
    "fit_body",
    "gain_significance",
    "raised_arm_frames",
    "scaled_body",
    "tracked_calibration_frames",
    "write_body_toml",
]
