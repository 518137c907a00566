"""The pose transition model of eq. 17 (§3.7), learned from motion data.

    p(π_t, x_t | π_{t-1}, x_{t-1}) = p(d_torso) p(d_lsh) p(d_lel | d_lsh) p(d_lwr | d_lel)
                                     p(d_rsh) p(d_rel | d_rsh) p(d_rwr | d_rel)

d_k is the magnitude (m) of the displacement of keypoint k of B (eq. 7)
between two consecutive frames; "torso" is the torso centre.  The head
centre is not used (eq. 17 leaves it out).

Representation.  Every factor is a table of log densities on one uniform
grid in u = log d (nodes u0 + i du, ``du`` = 0.05 by default, i.e. 5 %
steps in d), so evaluation is a look-up with linear interpolation in u
(:mod:`._transition_kernels`).  Densities are densities in d (1/m).

Marginals (torso, shoulders).  Three candidate families, chosen per factor
by the mean held-out log-likelihood (one source in five held out when there
are at least five sources, else one block of 50 displacements in five):
a histogram of u smoothed by a Gaussian of width h in u (h from
:data:`HISTOGRAM_BANDWIDTHS`, a kernel density estimate in log space), a
log-normal (the maximum-likelihood fit of log d) and a gamma distribution
(maximum likelihood, location 0).  The chosen candidate is refitted on all
data.  Conditionals (elbow | shoulder, wrist | elbow): a 2D histogram of
(u_parent, u_child), Gaussian-smoothed (width chosen by held-out
likelihood from :data:`CONDITIONAL_BANDWIDTHS`), each parent row shrunk
towards the child's pooled histogram with :data:`SHRINKAGE_COUNTS`
pseudo-counts (rows with few samples borrow the pooled shape) and
normalised per parent node.  Every density (marginal and conditional row)
is mixed with weight ``floor_weight`` with a density uniform in u over the
grid, so an unseen displacement inside the grid gets a small finite density
(log p ≥ log(floor_weight / (span of u)) - u); the grid spans 0.01 mm up to
four times the largest training displacement, and beyond it p ~ d^-2.

Frame rate.  Displacements are learned at the sequence frame rate.
:meth:`TransitionModel.at_frame_rate` rescales a model to another rate
assuming smooth motion, d ≈ |v| dt, i.e. d scales with r = f_old / f_new:
p_new(d) = p_old(d / r) / r, which on the log grid is a shift of the nodes by
log r and of the values by -log r (exact for the tables).  The assumption
fails for jitter (noise does not scale with dt) and when dt is long enough
for the velocity to change within a frame; the tests compare a rescaled fit
with a direct fit at 20 and 60 fps.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace

import numpy as np

from mvpose.body.body_model import BodyModel, load_body_model
from mvpose.body.kinematics import keypoints as fk_keypoints
from mvpose.errors import MvposeError
from mvpose.models import _transition_kernels as _k
from mvpose.motion.clip import MotionClip, resample
from mvpose.sequence.pose_table import PoseTable

FORMAT = "mvpose.transition_model/1"
#: Names of the factors of eq. 17, in order; marginals first, then conditionals.
MARGINAL_NAMES: tuple[str, ...] = ("torso", "l_shoulder", "r_shoulder")
CONDITIONAL_NAMES: tuple[str, ...] = ("l_elbow|l_shoulder", "l_wrist|l_elbow", "r_elbow|r_shoulder", "r_wrist|r_elbow")
#: Keypoint index (of B, eq. 7) of each marginal, and (parent, child) of each conditional.
MARGINAL_KEYPOINTS: tuple[int, ...] = (0, 2, 5)
CONDITIONAL_KEYPOINTS: tuple[tuple[int, int], ...] = ((2, 3), (3, 4), (5, 6), (6, 7))
#: Names of the seven keypoints whose displacement histograms are kept (counts rows).
COUNT_NAMES: tuple[str, ...] = ("torso", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist")
MARGINAL_FAMILIES: tuple[str, ...] = ("histogram", "lognormal", "gamma")
HISTOGRAM_BANDWIDTHS: tuple[float, ...] = (0.05, 0.1, 0.2, 0.4)
CONDITIONAL_BANDWIDTHS: tuple[float, ...] = (0.1, 0.2, 0.4)
SHRINKAGE_COUNTS = 20.0
D_MIN = 1e-5  # m, first grid node at the fit frame rate
HELDOUT_BLOCK = 50


class TransitionModelError(MvposeError, ValueError):
    """Bad training input for, or malformed stored arrays of, a transition model."""


@dataclass(frozen=True, eq=False)
class TransitionModel:
    """Fitted displacement densities of eq. 17 at ``frame_rate`` (fps).

    u0, du : the grid of u = log d (d in m): nodes u0 + i du, i < G.
    marginal_log_pdf : (3, G) log p(d) (1/m) at the nodes for :data:`MARGINAL_NAMES`.
    conditional_log_pdf : (4, G, G) log p(d_child | d_parent) [parent node, child node]
        for :data:`CONDITIONAL_NAMES`.
    marginal_family : chosen family per marginal; marginal_params (3, 2): (h, nan) for a
        histogram, (mu, sigma) of log d for a log-normal, (shape k, scale m) for a gamma.
    conditional_bandwidth : (4,) smoothing width in u of each conditional.
    heldout_log_likelihood : (3, F) mean held-out log-likelihood of each candidate
        (histogram widths of :data:`HISTOGRAM_BANDWIDTHS`, then lognormal, gamma); NaN when
        nothing was held out.
    counts : (7, G) histogram of u of each keypoint of :data:`COUNT_NAMES` (for plots).
    n_frames, n_pairs : frames and consecutive-frame pairs seen (at the fit rate).
    sources : where the training motion came from.
    """

    frame_rate: float
    u0: float
    du: float
    marginal_log_pdf: np.ndarray
    conditional_log_pdf: np.ndarray
    marginal_family: tuple[str, ...]
    marginal_params: np.ndarray
    conditional_bandwidth: np.ndarray
    heldout_log_likelihood: np.ndarray
    counts: np.ndarray
    floor_weight: float
    n_frames: int
    n_pairs: int
    sources: tuple[str, ...]
    fit_frame_rate: float

    @property
    def n_nodes(self) -> int:
        return int(self.marginal_log_pdf.shape[1])

    @property
    def nodes(self) -> np.ndarray:
        """(G,) grid nodes in u = log d."""
        return self.u0 + self.du * np.arange(self.n_nodes)

    # ----------------------------------------------------------------- fitting
    @classmethod
    def fit(
        cls,
        sources,
        frame_rate: float,
        *,
        body: BodyModel | None = None,
        marginal: str = "auto",
        du: float = 0.05,
        floor_weight: float = 1e-3,
    ) -> TransitionModel:
        """Learn the densities of eq. 17 from motion at ``frame_rate`` (fps).

        ``sources``: a list of :class:`MotionClip` (resampled to ``frame_rate``,
        keypoints by forward kinematics of ``body``, the generic model by
        default, so the model lives in the estimator's body) and/or keypoint
        sequences (F, 8, 3) in m, taken to be at ``frame_rate`` already.
        ``marginal``: "auto" (held-out choice) or one of :data:`MARGINAL_FAMILIES`.
        """
        frame_rate = _positive("frame_rate", frame_rate)
        if marginal != "auto" and marginal not in MARGINAL_FAMILIES:
            raise TransitionModelError(f"marginal must be 'auto' or one of {MARGINAL_FAMILIES}, got {marginal!r}")
        sources = list(sources)
        if not sources:
            raise TransitionModelError("fit: no training motion given (pass MotionClips or (F, 8, 3) keypoint arrays)")
        tracks, names = [], []
        for i, src in enumerate(sources):
            if isinstance(src, MotionClip):
                body = body or load_body_model()
                same = abs(src.frame_rate - frame_rate) <= 1e-4 * frame_rate  # BVH "0.0333333" is 30 fps
                clip = src if same else resample(src, frame_rate)
                tracks.append(fk_keypoints(body, clip.poses, clip.roots))
                names.append(src.source)
            else:
                kp = np.asarray(src, dtype=np.float64)
                if kp.ndim != 3 or kp.shape[1:] != (8, 3) or not np.isfinite(kp).all():
                    raise TransitionModelError(
                        f"fit: source {i} must be a MotionClip or finite keypoints (F, 8, 3) in m; got {kp.shape}"
                    )
                tracks.append(kp)
                names.append(f"keypoints[{i}]")
        return _fit_tracks(tracks, names, frame_rate, marginal, du, floor_weight)

    @classmethod
    def fit_tables(cls, tables, frame_rate: float, *, body: BodyModel | None = None, **kwargs) -> TransitionModel:
        """Learn from ground-truth tables (:class:`PoseTable` or ``groundtruth.csv`` paths): see :func:`table_clips`."""
        clips = []
        for i, t in enumerate(tables):
            if isinstance(t, PoseTable):
                clips += table_clips(t, f"table[{i}]")
            else:
                from mvpose.sequence.pose_table import read_pose_table

                clips += table_clips(read_pose_table(t), str(t))
        if not clips:
            raise TransitionModelError("fit_tables: the tables hold no run of two or more consecutive frames")
        return cls.fit(clips, frame_rate, body=body, **kwargs)

    # -------------------------------------------------------------- evaluation
    def log_likelihood(self, kp_prev, kp_next) -> np.ndarray:
        """(N,) log p(π_t, x_t | π_{t-1}, x_{t-1}) (eq. 17) for keypoints (N, 8, 3) or (8, 3), m."""
        a = _keypoints("kp_prev", kp_prev)
        b = _keypoints("kp_next", kp_next)
        if a.shape != b.shape:
            raise TransitionModelError(f"kp_prev {a.shape} and kp_next {b.shape} must have the same shape")
        out = np.empty(a.shape[0])
        _k.log_likelihood_pairs_kernel(a, b, self.marginal_log_pdf, self.conditional_log_pdf, self.u0, self.du, out)
        return out

    def log_likelihood_matrix(self, kp_a, kp_b) -> np.ndarray:
        """(M, K) log p(b_j | a_i) (eq. 17) for every pair of keypoints a (M, 8, 3) -> b (K, 8, 3)."""
        a = _keypoints("kp_a", kp_a)
        b = _keypoints("kp_b", kp_b)
        out = np.empty((a.shape[0], b.shape[0]))
        _k.log_likelihood_matrix_kernel(a, b, self.marginal_log_pdf, self.conditional_log_pdf, self.u0, self.du, out)
        return out

    def marginal_log_pdf_at(self, name: str, d) -> np.ndarray:
        """log p(d) (1/m) of marginal ``name`` (:data:`MARGINAL_NAMES`) at displacements d (m)."""
        table = self.marginal_log_pdf[_index(MARGINAL_NAMES, name)]
        u = _log_d(d)
        out = np.empty(u.shape[0])
        _k.marginal_eval_kernel(table, self.u0, self.du, u, out)
        return out.reshape(np.shape(d))

    def conditional_log_pdf_at(self, name: str, d_child, d_parent) -> np.ndarray:
        """log p(d_child | d_parent) (1/m) of conditional ``name`` (:data:`CONDITIONAL_NAMES`), m."""
        table = self.conditional_log_pdf[_index(CONDITIONAL_NAMES, name)]
        uc, up = np.broadcast_arrays(
            _log_d(d_child).reshape(np.shape(d_child)), _log_d(d_parent).reshape(np.shape(d_parent))
        )
        out = np.empty(uc.size)
        _k.conditional_eval_kernel(
            table, self.u0, self.du, np.ascontiguousarray(up.ravel()), np.ascontiguousarray(uc.ravel()), out
        )
        return out.reshape(uc.shape)

    # -------------------------------------------------------------- frame rate
    def at_frame_rate(self, frame_rate: float) -> TransitionModel:
        """The model for another frame rate, assuming d ∝ dt (smooth motion; see the module docstring)."""
        frame_rate = _positive("frame_rate", frame_rate)
        log_r = float(np.log(self.frame_rate / frame_rate))
        params = self.marginal_params.copy()
        for i, fam in enumerate(self.marginal_family):
            if fam == "lognormal":
                params[i, 0] += log_r
            elif fam == "gamma":
                params[i, 1] *= np.exp(log_r)
        return replace(
            self,
            frame_rate=frame_rate,
            u0=self.u0 + log_r,
            marginal_log_pdf=self.marginal_log_pdf - log_r,
            conditional_log_pdf=self.conditional_log_pdf - log_r,
            marginal_params=params,
        )

    # ----------------------------------------------------------------- storage
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Arrays for an HDF5 group (one dataset per key); provenance as a UTF-8 JSON byte string."""
        provenance = {
            "format": FORMAT,
            "frame_rate": self.frame_rate,
            "fit_frame_rate": self.fit_frame_rate,
            "floor_weight": self.floor_weight,
            "n_frames": self.n_frames,
            "n_pairs": self.n_pairs,
            "marginal_family": list(self.marginal_family),
            "sources": list(self.sources),
        }
        return {
            "grid": np.array([self.u0, self.du]),
            "marginal_log_pdf": self.marginal_log_pdf,
            "conditional_log_pdf": self.conditional_log_pdf,
            "marginal_params": self.marginal_params,
            "conditional_bandwidth": self.conditional_bandwidth,
            "heldout_log_likelihood": self.heldout_log_likelihood,
            "counts": self.counts,
            "provenance": np.bytes_(json.dumps(provenance).encode("utf-8")),
        }

    @classmethod
    def from_arrays(cls, arrays) -> TransitionModel:
        """Inverse of :meth:`to_arrays` (a dict or an h5py group); refuses missing or malformed entries."""
        need = ("grid", "marginal_log_pdf", "conditional_log_pdf", "marginal_params", "conditional_bandwidth",
                "heldout_log_likelihood", "counts", "provenance")  # fmt: skip
        missing = [k for k in need if k not in arrays]
        if missing:
            raise TransitionModelError(f"transition model arrays lack {missing}; rerun `mvpose train` to rebuild them")
        raw = arrays["provenance"]
        raw = raw if isinstance(raw, bytes) else raw[()]
        try:
            prov = json.loads(bytes(raw).decode("utf-8"))
        except (ValueError, TypeError) as exc:
            raise TransitionModelError(f"transition model provenance is not UTF-8 JSON: {exc}") from exc
        if prov.get("format") != FORMAT:
            raise TransitionModelError(f"transition model format {prov.get('format')!r} is not {FORMAT!r}; retrain")
        grid = np.asarray(arrays["grid"], dtype=np.float64)
        m = np.ascontiguousarray(arrays["marginal_log_pdf"], dtype=np.float64)
        c = np.ascontiguousarray(arrays["conditional_log_pdf"], dtype=np.float64)
        g = m.shape[-1] if m.ndim == 2 else -1
        if grid.shape != (2,) or m.shape != (3, g) or c.shape != (4, g, g) or g < 2 or not grid[1] > 0:
            raise TransitionModelError(
                f"transition model arrays malformed: grid {grid.shape}, marginal_log_pdf {m.shape}, "
                f"conditional_log_pdf {c.shape} (expected (2,), (3, G), (4, G, G))"
            )
        return cls(
            frame_rate=float(prov["frame_rate"]),
            u0=float(grid[0]),
            du=float(grid[1]),
            marginal_log_pdf=m,
            conditional_log_pdf=c,
            marginal_family=tuple(prov["marginal_family"]),
            marginal_params=np.asarray(arrays["marginal_params"], dtype=np.float64),
            conditional_bandwidth=np.asarray(arrays["conditional_bandwidth"], dtype=np.float64),
            heldout_log_likelihood=np.asarray(arrays["heldout_log_likelihood"], dtype=np.float64),
            counts=np.asarray(arrays["counts"], dtype=np.int64),
            floor_weight=float(prov["floor_weight"]),
            n_frames=int(prov["n_frames"]),
            n_pairs=int(prov["n_pairs"]),
            sources=tuple(prov["sources"]),
            fit_frame_rate=float(prov["fit_frame_rate"]),
        )


# --------------------------------------------------------------------- helpers
def table_clips(table: PoseTable, source: str = "table") -> list[MotionClip]:
    """Runs of consecutive frames (per person, finite pose) of a ground-truth table as clips.

    The frame rate is 1 / median time step of the run; legs are zeros (unused).
    """
    clips = []
    for person in np.unique(table.person[table.person >= 0]):
        rows = np.flatnonzero(
            (table.person == person) & np.isfinite(table.pose).all(1) & np.isfinite(table.root).all(1)
        )
        rows = rows[np.argsort(table.frame[rows], kind="stable")]
        breaks = np.flatnonzero(np.diff(table.frame[rows]) != 1) + 1
        for run in np.split(rows, breaks):
            if run.size < 2:
                continue
            step = float(np.median(np.diff(table.time[run])))
            if not step > 0:
                raise TransitionModelError(f"{source}: person {person} has non-increasing times; fix the 'time' column")
            n = run.size
            clips.append(
                MotionClip(1.0 / step, table.pose[run], table.root[run], np.zeros((n, 2, 4, 3)),
                           f"{source}:person={person}:frames={table.frame[run[0]]}-{table.frame[run[-1]]}")
            )  # fmt: skip
    return clips


def _positive(name: str, value) -> float:
    value = float(value)
    if not value > 0 or not np.isfinite(value):
        raise TransitionModelError(f"{name} must be a positive frame rate (fps), got {value}")
    return value


def _index(names: tuple[str, ...], name: str) -> int:
    if name not in names:
        raise TransitionModelError(f"unknown factor {name!r}; use one of {names}")
    return names.index(name)


def _keypoints(name: str, kp) -> np.ndarray:
    a = np.asarray(kp, dtype=np.float64)
    if a.shape == (8, 3):
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (8, 3):
        raise TransitionModelError(f"{name} must have shape (N, 8, 3) (keypoints B of eq. 7, m); got {a.shape}")
    return np.ascontiguousarray(a)


def _log_d(d) -> np.ndarray:
    d = np.asarray(d, dtype=np.float64).ravel()
    return np.log(np.maximum(d, np.finfo(np.float64).tiny))


def _mass(q: np.ndarray, du: float) -> np.ndarray:
    """Integral over u of the tabulated densities q (rows, grid on the last axis), tails included.

    Trapezoid over the nodes, plus q(u_0) below the first node (p(d) constant on [0, d_0]
    has mass p(d_0) d_0 = q(u_0)) and q(u_last) / (TAIL_POWER - 1) beyond the last one.
    """
    first, last = q[..., :1], q[..., -1:]
    return du * (q.sum(axis=-1, keepdims=True) - 0.5 * (first + last)) + first + last / (_k.TAIL_POWER - 1.0)


def _with_floor(q: np.ndarray, du: float, floor_weight: float) -> np.ndarray:
    """Mix densities in u (rows of q, last axis the grid) with a uniform one; each row has total mass 1."""
    uniform = 1.0 / _mass(np.ones(q.shape[-1]), du)
    return (1.0 - floor_weight) * q / _mass(q, du) + floor_weight * uniform


def _u_histogram(u: np.ndarray, u0: float, du: float, g: int) -> np.ndarray:
    """Counts of u in bins centred on the nodes (values beyond the grid land in the edge bins)."""
    idx = np.clip(np.rint((u - u0) / du).astype(np.int64), 0, g - 1)
    return np.bincount(idx, minlength=g)


def _candidate_q(family: str, h: float, u_train: np.ndarray, nodes: np.ndarray, du: float) -> tuple[np.ndarray, tuple]:
    """Density in u at the nodes of one candidate family fitted to u_train; and its parameters."""
    from scipy import stats  # heavy imports, only when fitting
    from scipy.ndimage import gaussian_filter1d

    if family == "histogram":
        q = gaussian_filter1d(
            _u_histogram(u_train, nodes[0], du, nodes.size).astype(np.float64), h / du, mode="constant"
        )
        return q, (h, np.nan)
    if family == "lognormal":
        mu, sigma = float(u_train.mean()), float(max(u_train.std(), 1e-6))
        return stats.norm.pdf(nodes, mu, sigma), (mu, sigma)
    k, _, scale = stats.gamma.fit(np.exp(u_train), floc=0.0)
    return np.exp(stats.gamma.logpdf(np.exp(nodes), k, scale=scale) + nodes), (k, scale)


def _marginal_table(q: np.ndarray, nodes: np.ndarray, du: float, floor_weight: float) -> np.ndarray:
    return np.log(_with_floor(q, du, floor_weight)) - nodes


def _conditional_table(up, uc, nodes, du, h, floor_weight) -> np.ndarray:
    from scipy.ndimage import gaussian_filter

    g, u0 = nodes.size, nodes[0]
    ip = np.clip(np.rint((up - u0) / du).astype(np.int64), 0, g - 1)
    ic = np.clip(np.rint((uc - u0) / du).astype(np.int64), 0, g - 1)
    hist = np.zeros((g, g))
    np.add.at(hist, (ip, ic), 1.0)
    hist = gaussian_filter(hist, h / du, mode="constant")
    pooled = hist.sum(axis=0)
    pooled = pooled / (pooled.sum() * du)
    rows = hist.sum(axis=1, keepdims=True)
    q = (hist / du + SHRINKAGE_COUNTS * pooled) / (rows + SHRINKAGE_COUNTS)
    return np.log(_with_floor(q, du, floor_weight)) - nodes[None, :]


def _choose(marginal: str, scores: np.ndarray | None, candidates: list[tuple[str, float]]) -> int:
    """Index of the chosen candidate from per-sample held-out log-likelihoods scores (C, n).

    "auto": the better parametric family (log-normal or gamma) unless the best histogram beats
    it by more than two standard errors of the mean paired difference (parsimony); a forced
    family takes its best bandwidth.  Without held-out data: the log-normal, or h = 0.1.
    """
    hist = [c for c, (fam, _) in enumerate(candidates) if fam == "histogram"]
    param = [c for c, (fam, _) in enumerate(candidates) if fam != "histogram"]
    if scores is None:
        if marginal == "histogram":
            return hist[1]
        return next(c for c in param if candidates[c][0] == ("gamma" if marginal == "gamma" else "lognormal"))
    means = scores.mean(axis=1)
    if marginal != "auto":
        pool = [c for c, (fam, _) in enumerate(candidates) if fam == marginal]
        return pool[int(np.argmax(means[pool]))]
    bh, bp = hist[int(np.argmax(means[hist]))], param[int(np.argmax(means[param]))]
    diff = scores[bh] - scores[bp]
    se = diff.std() / np.sqrt(max(diff.size, 1))
    return bh if diff.mean() > 2.0 * se else bp


def _heldout_mask(lengths: list[int]) -> np.ndarray:
    """True for held-out displacements: every 5th source (>= 5 sources) or every 5th block of 50."""
    if len(lengths) >= 5:
        return np.concatenate([np.full(n, i % 5 == 4) for i, n in enumerate(lengths)])
    return np.concatenate([(np.arange(n) // HELDOUT_BLOCK) % 5 == 4 for n in lengths])


def _fit_tracks(tracks, names, frame_rate, marginal, du, floor_weight) -> TransitionModel:
    disp = [np.linalg.norm(np.diff(kp, axis=0), axis=-1)[:, _k.FACTOR_KEYPOINTS] for kp in tracks if kp.shape[0] >= 2]
    if not disp:
        raise TransitionModelError("fit: every source is shorter than two frames; no displacement to learn from")
    d = np.concatenate(disp)  # (n_pairs, 7) in COUNT_NAMES order
    held = _heldout_mask([x.shape[0] for x in disp])
    has_heldout = bool(held.any() and (~held).any())
    u_min = float(np.log(D_MIN))
    u_max = float(np.log(max(4.0 * d.max(), 10 * D_MIN)))
    g = int(np.ceil((u_max - u_min) / du)) + 1
    nodes = u_min + du * np.arange(g)
    u = np.log(np.maximum(d, D_MIN))
    counts = np.stack([_u_histogram(u[:, j], u_min, du, g) for j in range(7)])

    candidates = [("histogram", h) for h in HISTOGRAM_BANDWIDTHS] + [("lognormal", 0.0), ("gamma", 0.0)]
    m_tables, families, params = np.empty((3, g)), [], np.empty((3, 2))
    heldout = np.full((3, len(candidates)), np.nan)
    for i, kp in enumerate(MARGINAL_KEYPOINTS):
        col = _count_col(kp)
        scores = np.empty((len(candidates), int(held.sum())))
        if has_heldout:
            for c, (fam, h) in enumerate(candidates):
                q, _ = _candidate_q(fam, h, u[~held, col], nodes, du)
                table = _marginal_table(q, nodes, du, floor_weight)
                _k.marginal_eval_kernel(table, u_min, du, np.ascontiguousarray(u[held, col]), scores[c])
            heldout[i] = scores.mean(axis=1)
        best = _choose(marginal, scores if has_heldout else None, candidates)
        fam, h = candidates[best]
        q, p = _candidate_q(fam, h, u[:, col], nodes, du)
        m_tables[i], params[i] = _marginal_table(q, nodes, du, floor_weight), p
        families.append(fam)

    c_tables, c_bw = np.empty((4, g, g)), np.empty(4)
    for i, (kp_p, kp_c) in enumerate(CONDITIONAL_KEYPOINTS):
        cp, cc = _count_col(kp_p), _count_col(kp_c)
        scores = []
        for h in CONDITIONAL_BANDWIDTHS:
            if not has_heldout:
                break
            table = _conditional_table(u[~held, cp], u[~held, cc], nodes, du, h, floor_weight)
            out = np.empty(int(held.sum()))
            up, uc = np.ascontiguousarray(u[held, cp]), np.ascontiguousarray(u[held, cc])
            _k.conditional_eval_kernel(table, u_min, du, up, uc, out)
            scores.append(out.mean())
        c_bw[i] = CONDITIONAL_BANDWIDTHS[int(np.argmax(scores))] if scores else CONDITIONAL_BANDWIDTHS[1]
        c_tables[i] = _conditional_table(u[:, cp], u[:, cc], nodes, du, c_bw[i], floor_weight)
    return TransitionModel(
        frame_rate=frame_rate,
        u0=u_min,
        du=du,
        marginal_log_pdf=np.ascontiguousarray(m_tables),
        conditional_log_pdf=np.ascontiguousarray(c_tables),
        marginal_family=tuple(families),
        marginal_params=params,
        conditional_bandwidth=c_bw,
        heldout_log_likelihood=heldout,
        counts=counts,
        floor_weight=float(floor_weight),
        n_frames=int(sum(kp.shape[0] for kp in tracks)),
        n_pairs=int(d.shape[0]),
        sources=tuple(names),
        fit_frame_rate=frame_rate,
    )


def _count_col(keypoint: int) -> int:
    """Column of keypoint (index into B) in the (n, 7) displacement array."""
    return int(np.flatnonzero(_k.FACTOR_KEYPOINTS == keypoint)[0])
