"""The adaptive texture model of §3.8 (eqs. 18–20): per-texel isotropic Gaussians in normalised RGB.

Every texel of every body part's texture map (:class:`TextureLayout`,
R_b x R_b per part, Appendix A.6) holds a mean colour μ (normalised RGB,
:mod:`mvpose.texture.texture_acquisition`) and a variance σ².  The model is
built from the poses of the best trajectory (§3.8): each :meth:`update`
acquires the fused texture maps of one pose and applies

    μ_t  = (1 − α) μ_{t−1} + α X_t                                   (eq. 18)
    σ²_t = (1 − α) σ²_{t−1} + α (X_t − μ_t)ᵀ(X_t − μ_t)              (eq. 19)

to every texel seen in that frame (α = 0.1, Appendix A.6).  A texel seen for
the first time is initialised with μ = X and the user-defined variance
``initial_variance``; texels never seen stay *untextured* (NaN in the maps).
σ² is the scalar of eq. 19, i.e. the expected squared colour distance over
the three channels, and the covariance of the isotropic Gaussian is σ² I.

A pose hypothesis is compared with the model by acquiring its texture maps
from the current images and taking, per part b, the average Mahalanobis
distance over the texels textured in both (eq. 20, with Σ⁻¹ = I / σ²):

    d_b = mean_i sqrt((X_i − μ_i)ᵀ (X_i − μ_i) / max(σ_i², min_variance)).

``min_variance`` floors σ² so that a texel whose colour never changed (σ²
shrinking by (1 − α) per frame) cannot make one sample decisive.  The
texture log-likelihood added to the shape term of eq. 9 is

    log p_T = − weight · D,   D = mean over parts of d_b   (``part_reduction="mean"``, default)
                              D = Σ_b d_b                  (``part_reduction="sum"``),

so a hypothesis one model standard deviation worse on average loses
``weight`` (default 1.0, the ``texture.weight`` of the estimate
configuration: comparable to a chamfer distance σ_px worse in one camera of
eq. 9).  The mean over parts keeps every part's vote equal (the 32 x 32
torso would otherwise outweigh the arms, which are what hypotheses differ
in) and does not grow with the number of parts in view.  A part the model has
textured but the hypothesis shows no common texel of counts
``missing_part_distance`` (default 3.0, as far as a clearly wrong colour), so
hiding a part is never rewarded; None leaves such parts out.

For speed the likelihood compares the texels of every ``likelihood_stride``-th
row and column of each map (default 2: a quarter of the texels, 624 of 2496,
still 16 per hand); :meth:`update` always acquires every texel.

``likelihood_parts`` (default: all, as in the paper) names the parts the
likelihood compares; the others are still acquired and learned.  With the arm
search the fast preset compares the torso, neck and head only (``[texture]
likelihood_parts``): the model learns each frame's texture from that frame's
estimate, so an arm the estimate put in the wrong place is learned from the
wrong pixels, and the arm texels then favour arms in that wrong place over the
search's better ones (docs/texture.md); the torso's and head's texture is what
tells front from back.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.errors import MvposeError
from mvpose.texture import _texture_kernels as _k
from mvpose.texture.texture_acquisition import (
    DEFAULT_LUMINANCE_STRIDE,
    DEFAULT_MIN_COS,
    AcquiredTextures,
    acquire_textures,
    check_layout,
    kernel_geometry,
    part_transforms,
    stack_cameras,
)
from mvpose.texture.texture_layout import TextureLayout

#: Learning rate α of eqs. 18–19 (Appendix A.6).
DEFAULT_ALPHA = 0.1
#: σ² (normalised RGB²) of a texel at its first acquisition ("user-defined"; σ = 0.1, a tenth of L).
DEFAULT_INITIAL_VARIANCE = 0.01
#: Weight of log p_T = −weight · D in the verification score.
DEFAULT_WEIGHT = 1.0
#: Floor of σ² in the eq. 20 distance (σ = 0.01).
DEFAULT_MIN_VARIANCE = 1e-4
#: Row / column step of the texels compared by the likelihood.
DEFAULT_LIKELIHOOD_STRIDE = 2
#: d_b of a part textured in the model but not seen in a hypothesis.
DEFAULT_MISSING_PART_DISTANCE = 3.0
#: Version of the :meth:`TextureModel.to_arrays` layout.
FORMAT_VERSION = 1
PART_REDUCTIONS = ("mean", "sum")


def _stored_parts(model, arrays: Mapping[str, np.ndarray]) -> tuple[str, ...] | None:
    """The likelihood parts of stored arrays (None: all, for arrays written before they were stored)."""
    if "likelihood_parts" not in arrays:
        return None
    mask = np.asarray(arrays["likelihood_parts"]).astype(bool)
    if mask.shape != (len(model.part_names),):
        raise MvposeError(f"stored likelihood_parts have shape {mask.shape}, expected ({len(model.part_names)},)")
    return tuple(n for n, m in zip(model.part_names, mask, strict=True) if m)


def _positive(name: str, value, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MvposeError(f"texture model: {name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise MvposeError(f"texture model: {name} must be a finite number {bound}, got {value!r}")
    return v


class TextureModel:
    """Per-texel Gaussian texture model of one subject (§3.8); build it with :meth:`from_model`.

    State (flat over the layout's T texels): ``mean`` (T, 3) normalised RGB, ``variance`` (T,),
    ``textured`` (T,) bool, ``n_updates`` (T,) number of acquisitions that saw the texel.
    """

    def __init__(
        self,
        model,
        layout: TextureLayout,
        *,
        alpha: float = DEFAULT_ALPHA,
        initial_variance: float = DEFAULT_INITIAL_VARIANCE,
        weight: float = DEFAULT_WEIGHT,
        min_variance: float = DEFAULT_MIN_VARIANCE,
        min_cos: float = DEFAULT_MIN_COS,
        likelihood_stride: int = DEFAULT_LIKELIHOOD_STRIDE,
        part_reduction: str = "mean",
        missing_part_distance: float | None = DEFAULT_MISSING_PART_DISTANCE,
        max_texel_distance: float | None = None,
        luminance_stride: int = DEFAULT_LUMINANCE_STRIDE,
        likelihood_parts: Sequence[str] | None = None,
    ) -> None:
        check_layout(layout, model)
        a = _positive("alpha", alpha)
        if a > 1.0:
            raise MvposeError(f"texture model: alpha (learning rate of eqs. 18-19) must lie in (0, 1], got {alpha}")
        if part_reduction not in PART_REDUCTIONS:
            raise MvposeError(f"texture model: part_reduction must be one of {PART_REDUCTIONS}, got {part_reduction!r}")
        if not -1.0 <= float(min_cos) < 1.0:
            raise MvposeError(f"texture model: min_cos must lie in [-1, 1), got {min_cos}")
        if int(luminance_stride) != luminance_stride or int(luminance_stride) < 1:
            raise MvposeError(f"texture model: luminance_stride must be a whole number >= 1, got {luminance_stride!r}")
        self.model = model
        self.layout = layout
        names = tuple(model.part_names)
        chosen = names if likelihood_parts is None else tuple(likelihood_parts)
        unknown = sorted(set(chosen) - set(names))
        if unknown or not chosen:
            raise MvposeError(f"texture model: likelihood_parts must name some of the body's parts {names}; "
                              f"got {list(chosen)}")  # fmt: skip
        #: (P,) bool: the parts whose texels the likelihood compares (all are acquired and learned).
        self.likelihood_mask = np.array([n in chosen for n in names], dtype=np.bool_)
        self.alpha = a
        self.initial_variance = _positive("initial_variance", initial_variance)
        self.weight = _positive("weight", weight, allow_zero=True)
        self.min_variance = _positive("min_variance", min_variance)
        self.min_cos = float(min_cos)
        self.likelihood_stride = likelihood_stride
        self.part_reduction = part_reduction
        self.missing_part_distance = (
            None
            if missing_part_distance is None
            else _positive("missing_part_distance", missing_part_distance, allow_zero=True)
        )
        self.max_texel_distance = (
            None if max_texel_distance is None else _positive("max_texel_distance", max_texel_distance)
        )
        self.luminance_stride = int(luminance_stride)
        t = layout.n_texels
        self.mean = np.zeros((t, 3))
        self.variance = np.zeros(t)
        self.textured = np.zeros(t, dtype=np.bool_)
        self.n_updates = np.zeros(t, dtype=np.int64)
        self.n_acquisitions = 0
        self.luminance_sum = 0.0

    @classmethod
    def from_model(
        cls,
        model,
        *,
        resolutions: dict[str, int] | None = None,
        alpha: float = DEFAULT_ALPHA,
        initial_variance: float = DEFAULT_INITIAL_VARIANCE,
        weight: float = DEFAULT_WEIGHT,
        **options,
    ) -> TextureModel:
        """An empty model for ``model`` (a BodyModel) with map sides ``resolutions`` (Appendix A.6 defaults).

        ``options`` : ``min_variance``, ``min_cos``, ``likelihood_stride``, ``part_reduction``,
        ``missing_part_distance``, ``max_texel_distance``, ``luminance_stride`` (see the module docstring).
        """
        layout = TextureLayout.from_model(model, resolutions)
        return cls(model, layout, alpha=alpha, initial_variance=initial_variance, weight=weight, **options)

    # -- state ---------------------------------------------------------------

    @property
    def likelihood_stride(self) -> int:
        """Row / column step of the texels the likelihood compares (1: all)."""
        return self._likelihood_stride

    @likelihood_stride.setter
    def likelihood_stride(self, value: int) -> None:
        if int(value) != value or int(value) < 1:
            raise MvposeError(f"texture model: likelihood_stride must be a whole number >= 1, got {value!r}")
        self._likelihood_stride = int(value)
        self._update_likelihood_texels()

    def _update_likelihood_texels(self) -> None:
        texels = self.layout.subset(self._likelihood_stride)
        self._likelihood_texels = texels[self.likelihood_mask[self.layout.part[texels]]]

    @property
    def has_model(self) -> bool:
        """True once some texel has been textured (the likelihood is 0 before)."""
        return bool(self.textured.any())

    @property
    def display_luminance(self) -> float:
        """Mean scene luminance L of the acquisitions (multiplies normalised colours back for display)."""
        return self.luminance_sum / self.n_acquisitions if self.n_acquisitions else 3 * 128.0

    def mean_maps(self) -> dict[str, np.ndarray]:
        """{part: (R_b, R_b, 3)} mean normalised (r, g, b) per texel, NaN where untextured (row 0 = part's +z)."""
        m = np.where(self.textured[:, None], self.mean, np.nan)
        return self.layout.to_maps(m)

    def variance_maps(self) -> dict[str, np.ndarray]:
        """{part: (R_b, R_b)} σ² per texel (normalised RGB²), NaN where untextured."""
        return self.layout.to_maps(np.where(self.textured, self.variance, np.nan))

    def textured_maps(self) -> dict[str, np.ndarray]:
        """{part: (R_b, R_b)} bool, True where the texel has been textured."""
        return self.layout.to_maps(self.textured)

    def copy(self) -> TextureModel:
        """An independent copy (e.g. a snapshot for the progression figure)."""
        other = TextureModel.__new__(TextureModel)
        other.__dict__.update(self.__dict__)
        for name in ("mean", "variance", "textured", "n_updates"):
            setattr(other, name, getattr(self, name).copy())
        return other

    # -- acquisition and update (eqs. 18-19) -------------------------------------

    def acquire(self, images: Sequence, cameras: Sequence[PinholeCamera], poses, roots, **kw) -> AcquiredTextures:
        """Fused texture maps of poses (N, 13) / roots (N, 3) at every texel (:func:`acquire_textures`)."""
        kw.setdefault("min_cos", self.min_cos)
        kw.setdefault("luminance_stride", self.luminance_stride)
        return acquire_textures(self.layout, self.model, images, cameras, poses, roots, **kw)

    def update(self, images: Sequence, cameras: Sequence[PinholeCamera], pose, root, *, luminance=None) -> None:
        """Acquire the texture maps of one pose (13,) rad at root (3,) m and apply eqs. 18–19.

        ``images`` : full-resolution BGR uint8 frames (None: camera unusable); ``cameras`` : the
        full-resolution PinholeCameras; ``luminance`` : optional per-camera L.
        """
        p = np.asarray(pose, dtype=np.float64).reshape(-1)
        r = np.asarray(root, dtype=np.float64).reshape(-1)
        if p.shape != (13,) or r.shape != (3,):
            raise MvposeError(f"update takes one pose (13,) and one root (3,), got shapes {p.shape} and {r.shape}")
        acq = self.acquire(images, cameras, p[None], r[None], luminance=luminance)
        self.apply_measurement(acq.colours[0], acq.valid[0])
        lum = acq.luminance[np.isfinite(acq.luminance)]
        if lum.size:
            self.luminance_sum += float(lum.mean())
            self.n_acquisitions += 1

    def apply_measurement(self, colours, valid) -> None:
        """Eqs. 18–19 with a measured map ``colours`` (T, 3) normalised RGB at the texels where ``valid`` (T,)."""
        t = self.layout.n_texels
        x = np.ascontiguousarray(colours, dtype=np.float64)
        v = np.ascontiguousarray(valid, dtype=np.bool_)
        if x.shape != (t, 3) or v.shape != (t,):
            raise MvposeError(f"a texture measurement has colours ({t}, 3) and valid ({t},), got {x.shape}, {v.shape}")
        if not np.isfinite(x[v]).all():
            raise MvposeError("texture measurement: valid texels must have finite colours")
        _k.update_kernel(
            self.mean, self.variance, self.textured, self.n_updates, x, v, self.alpha, self.initial_variance
        )

    # -- likelihood (eq. 20) -----------------------------------------------------

    def _inv_var(self) -> np.ndarray:
        return 1.0 / np.maximum(self.variance, self.min_variance)

    def _cap(self) -> float:
        return np.inf if self.max_texel_distance is None else float(self.max_texel_distance)

    def map_distances(self, colours, valid) -> np.ndarray:
        """Eq. 20 per part of acquired maps: colours (N, T, 3), valid (N, T) -> (N, P) d_b (NaN: no common texel)."""
        x = np.ascontiguousarray(colours, dtype=np.float64)
        v = np.ascontiguousarray(valid, dtype=np.bool_)
        t = self.layout.n_texels
        if x.ndim != 3 or x.shape[1:] != (t, 3) or v.shape != x.shape[:2]:
            raise MvposeError(f"maps must be colours (N, {t}, 3) and valid (N, {t}), got {x.shape} and {v.shape}")
        sums = np.zeros((x.shape[0], self.layout.n_parts))
        counts = np.zeros((x.shape[0], self.layout.n_parts), dtype=np.int64)
        _k.map_distance_kernel(
            x, v, self.mean, self._inv_var(), self.textured, self.layout.part, self._cap(), sums, counts
        )
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)

    def part_distances(
        self, images: Sequence, cameras: Sequence[PinholeCamera], poses, roots, *, luminance=None
    ) -> np.ndarray:
        """(N, P) eq. 20 distances d_b of hypotheses (N, 13) rad / (N, 3) m, NaN where no texel is common.

        Compares the likelihood texels (every ``likelihood_stride``-th row and column) that the model has
        textured; the hypothesis maps are acquired and compared in one kernel, parallel over hypotheses.
        """
        transforms = part_transforms(self.model, poses, roots)
        n, n_parts = transforms.shape[0], self.layout.n_parts
        sums = np.zeros((n, n_parts))
        counts = np.zeros((n, n_parts), dtype=np.int64)
        texels = self._likelihood_texels[self.textured[self._likelihood_texels]]
        if n and texels.size:
            stack = stack_cameras(images, cameras, luminance=luminance, luminance_stride=self.luminance_stride)
            _k.hypothesis_distance_kernel(
                stack.images,
                stack.inv_luminance,
                transforms,
                np.ascontiguousarray(texels),
                *kernel_geometry(self.layout, stack),
                self.min_cos,
                True,
                self.mean,
                self._inv_var(),
                self._cap(),
                sums,
                counts,
            )
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)

    def combine_part_distances(self, distances) -> np.ndarray:
        """log p_T (N,) = −weight · D from per-part distances (N, P) (see the module docstring)."""
        d = np.array(distances, dtype=np.float64, ndmin=2)
        if d.ndim != 2 or d.shape[1] != self.layout.n_parts:
            raise MvposeError(f"part distances must have shape (N, {self.layout.n_parts}), got {d.shape}")
        modelled = np.zeros(self.layout.n_parts, dtype=bool)
        modelled[self.layout.part[self._likelihood_texels[self.textured[self._likelihood_texels]]]] = True
        d[:, ~modelled] = np.nan
        if self.missing_part_distance is not None:
            d[:, modelled] = np.where(np.isnan(d[:, modelled]), self.missing_part_distance, d[:, modelled])
        have = ~np.isnan(d)
        total = np.where(have, d, 0.0).sum(axis=1)
        if self.part_reduction == "mean":
            total = np.where(have.any(axis=1), total / np.maximum(have.sum(axis=1), 1), 0.0)
        return -self.weight * total + 0.0  # no negative zeros

    def log_likelihood(self, images: Sequence, cameras: Sequence[PinholeCamera], poses, roots, *, luminance=None):
        """(N,) log p_T of hypotheses (N, 13) rad at roots (N, 3) m; zeros while :attr:`has_model` is False.

        ``images`` / ``cameras`` : the current full-resolution frames (None entries skipped) and cameras.
        """
        if not self.has_model:
            n = np.atleast_2d(np.asarray(poses)).shape[0]
            return np.zeros(n)
        return self.combine_part_distances(self.part_distances(images, cameras, poses, roots, luminance=luminance))

    # -- storage ---------------------------------------------------------------------

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain numeric arrays of the whole model (for an HDF5 group): state, resolutions and settings."""
        missing = np.nan if self.missing_part_distance is None else self.missing_part_distance
        cap = np.nan if self.max_texel_distance is None else self.max_texel_distance
        return {
            "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
            "sq_params": np.array(self.layout.sq_params),
            "resolutions": np.array(self.layout.resolutions),
            "mean": self.mean.copy(),
            "variance": self.variance.copy(),
            "textured": self.textured.astype(np.uint8),
            "n_updates": self.n_updates.copy(),
            "n_acquisitions": np.array(self.n_acquisitions, dtype=np.int64),
            "luminance_sum": np.array(self.luminance_sum),
            "alpha": np.array(self.alpha),
            "initial_variance": np.array(self.initial_variance),
            "weight": np.array(self.weight),
            "min_variance": np.array(self.min_variance),
            "min_cos": np.array(self.min_cos),
            "likelihood_stride": np.array(self.likelihood_stride, dtype=np.int64),
            "part_reduction": np.array(PART_REDUCTIONS.index(self.part_reduction), dtype=np.int64),
            "missing_part_distance": np.array(missing),
            "max_texel_distance": np.array(cap),
            "luminance_stride": np.array(self.luminance_stride, dtype=np.int64),
            "likelihood_parts": self.likelihood_mask.astype(np.uint8),
        }

    @classmethod
    def from_arrays(cls, model, arrays: Mapping[str, np.ndarray]) -> TextureModel:
        """Rebuild a model written by :meth:`to_arrays` (e.g. read back from HDF5) for body ``model``."""
        try:
            version = int(np.asarray(arrays["format_version"]))
            sq = np.asarray(arrays["sq_params"], dtype=np.float64)
            res = np.asarray(arrays["resolutions"], dtype=np.int64)
        except KeyError as exc:
            raise MvposeError(
                f"texture model arrays lack {exc.args[0]!r}; write them with TextureModel.to_arrays"
            ) from None
        if version != FORMAT_VERSION:
            raise MvposeError(f"texture model arrays have format version {version}; this mvpose reads {FORMAT_VERSION}")
        if sq.shape != np.shape(model.sq_params) or not np.array_equal(sq, model.sq_params):
            raise MvposeError("the stored texture model was made for another body model (sq_params differ)")
        if res.shape != (len(model.part_names),):
            raise MvposeError(f"stored resolutions have shape {res.shape}, expected ({len(model.part_names)},)")
        resolutions = {name: int(r) for name, r in zip(model.part_names, res, strict=True)}

        def scalar(key, kind=float):
            try:
                return kind(np.asarray(arrays[key]))
            except KeyError:
                raise MvposeError(f"texture model arrays lack {key!r}") from None

        missing = scalar("missing_part_distance")
        cap = scalar("max_texel_distance")
        out = cls.from_model(
            model,
            resolutions=resolutions,
            alpha=scalar("alpha"),
            initial_variance=scalar("initial_variance"),
            weight=scalar("weight"),
            min_variance=scalar("min_variance"),
            min_cos=scalar("min_cos"),
            likelihood_stride=scalar("likelihood_stride", int),
            part_reduction=PART_REDUCTIONS[scalar("part_reduction", int)],
            missing_part_distance=None if math.isnan(missing) else missing,
            max_texel_distance=None if math.isnan(cap) else cap,
            luminance_stride=scalar("luminance_stride", int),
            likelihood_parts=_stored_parts(model, arrays),
        )
        t = out.layout.n_texels
        for key, shape, dtype in (
            ("mean", (t, 3), np.float64),
            ("variance", (t,), np.float64),
            ("textured", (t,), np.bool_),
            ("n_updates", (t,), np.int64),
        ):
            try:
                a = np.asarray(arrays[key])
            except KeyError:
                raise MvposeError(f"texture model arrays lack {key!r}") from None
            if a.shape != shape:
                raise MvposeError(f"stored texture model {key!r} has shape {a.shape}, expected {shape}")
            setattr(out, key, np.ascontiguousarray(a, dtype=dtype).copy())
        out.n_acquisitions = scalar("n_acquisitions", int)
        out.luminance_sum = scalar("luminance_sum")
        return out
