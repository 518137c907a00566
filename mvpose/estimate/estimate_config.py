"""Configuration of ``mvpose estimate`` (Appendix A.2, A.4–A.6): every parameter of the paper is a named field.

``configs/estimate/paper.toml`` holds the paper's values; ``fast.toml`` a
faster trade-off.  Lengths in cm as the paper gives them, pixels at the
library (exemplar) scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from mvpose.body.body_model import PART_NAMES
from mvpose.config.schema import from_table, meta, read_toml, to_table
from mvpose.errors import ConfigError

#: The robust pre-processing of docs/complex_environments.md: the [preprocess] values that hold up under gain
#: drift, textured clutter, lossy video against lossless plates and bystanders (measured there).
ROBUST_SETTINGS = {
    "noise_model": True,
    "clip_plates": True,
    "trusted_gain": True,
    "shadow_texture": True,
    "consistent_subject": True,
    "min_region_px": 200,
    "trim_rim": True,
}


@dataclass(frozen=True)
class PreprocessConfig:
    """§3.3, Appendix A.2."""

    h_torso_cm: float = field(default=70.0, metadata=meta(unit="cm", min=0.0, max=200.0))
    voxel_size_m: float = field(default=0.04, metadata=meta(unit="m", min=0.005, max=0.5))
    processing_long_side_px: int = field(default=640, metadata=meta(unit="px", min=64, max=8192))
    #: Without plates: label the pixels the clip never revealed by a per-frame graph cut on colour
    #: (mvpose.preprocess.unseen_background); false keeps their difference to the inpainted fill.
    refine_unseen: bool = True
    #: Features in each camera's upright view (mvpose.cameras.upright_view: the subject on the optical axis,
    #: the world vertical upright, no lens distortion) instead of the camera's own image (the paper's, which
    #: assumes upright cameras).  On a rolled rig it makes the detections better (exemplar verification) but
    #: not the final poses, and on upright rigs it costs accuracy (docs/upright_views.md): off by default.
    upright_views: bool = False
    #: Complex environments (mvpose.preprocess.robust_background, docs/complex_environments.md).  noise_model:
    #: per-pixel noise learned from the clip, each frame's deviation from the background scaled by
    #: min(1, noise_reference / noise) before the mixture, frames and plates blurred by smooth_px first;
    #: clip_plates: with plates, the background is what the clip shows wherever it shows the scene;
    #: trusted_gain: each frame's per-channel gain from pixels labelled background in the frame before;
    #: shadow_texture: what the mixture takes for shadow is foreground where the frame does not keep the
    #: background's texture (clothes the colour of the floor).
    noise_model: bool = False
    noise_reference: float = field(default=3.0, metadata=meta(unit="grey levels", min=0.5, max=50.0))
    smooth_px: float = field(default=1.5, metadata=meta(unit="px", min=0.0, max=10.0))
    clip_plates: bool = False
    trusted_gain: bool = False
    shadow_texture: bool = False
    #: Foreground regions smaller than min_region_px pixels (at a 640-px side) are dropped (the speckle texture
    #: and compression leave); the mask is dilated by dilate_px at the end (px at a 640-px side).
    min_region_px: int = field(default=0, metadata=meta(unit="px", min=0, max=100_000))
    #: With noise_model: the mask's outer band (round(smooth_px) + 1 px) is background where the unblurred frame
    #: shows the sharp plate there: the rim the blur adds round every silhouette is taken off.
    trim_rim: bool = False
    dilate_px: int = field(default=1, metadata=meta(unit="px", min=0, max=50))
    #: Subject selection by mvpose.preprocess.blobs.SubjectTrack: the first pick near where the cameras look,
    #: then consistent in size, height and position; a frame without such a blob has no subject.
    consistent_subject: bool = False
    #: A frame whose pre-processing is implausible is flagged in its health record (FrameFeatures.health):
    #: more than this share of the image foreground in the median camera, or more than this carved volume.
    health_max_foreground_fraction: float = field(default=0.25, metadata=meta(min=0.0, max=1.0))
    health_max_volume_m3: float = field(default=4.0, metadata=meta(unit="m^3", min=0.0, max=1000.0))
    #: With plates and every setting above at its plain value: the run's first robust_probe_frames frames are
    #: pre-processed first, and when most of them are implausible (the health record above: a speckle over
    #: textured or compressed footage, a gain step against the plates) the run uses the robust table
    #: (ROBUST_SETTINGS) instead (mvpose.estimate.preprocess_choice); false keeps the plain settings whatever
    #: the footage.
    robust_fallback: bool = True
    robust_probe_frames: int = field(default=3, metadata=meta(unit="frames", min=1, max=50))

    def is_plain(self) -> bool:
        """Every complex-environment setting (ROBUST_SETTINGS) at its plain, §3.3 value."""
        plain = PreprocessConfig()
        return all(getattr(self, k) == getattr(plain, k) for k in ROBUST_SETTINGS)

    def robust(self) -> PreprocessConfig:
        """These settings with the robust table of docs/complex_environments.md (ROBUST_SETTINGS) switched on."""
        return replace(self, **ROBUST_SETTINGS)

    def segmentation(self):
        """The :class:`~mvpose.preprocess.background_model.SegmentationConfig` these settings give."""
        from mvpose.preprocess.background_model import SegmentationConfig

        return SegmentationConfig(
            max_side=self.processing_long_side_px,
            refine_unseen=self.refine_unseen,
            noise_model=self.noise_model,
            noise_reference=self.noise_reference,
            smooth_px=self.smooth_px,
            clip_plates=self.clip_plates,
            trusted_gain=self.trusted_gain,
            shadow_texture=self.shadow_texture,
            min_region_px=self.min_region_px,
            trim_rim=self.trim_rim,
            dilate_px=self.dilate_px,
        )

    def health_limits(self):
        """The :class:`~mvpose.preprocess.frame_health.HealthLimits` these settings give."""
        from mvpose.preprocess.frame_health import HealthLimits

        return HealthLimits(
            max_foreground_fraction=self.health_max_foreground_fraction, max_volume_m3=self.health_max_volume_m3
        )

    def preprocessor(self, sequence, library_scale: float, *, use_plates: bool | None = None, n_threads: int = 1):
        """The :class:`~mvpose.preprocess.foreground_features.Preprocessor` of ``sequence`` with these settings,
        features at ``library_scale`` px/m: what ``mvpose estimate`` runs, and what ``mvpose render --stages``
        runs again to draw it."""
        from mvpose.preprocess.blobs import BlobCriteria
        from mvpose.preprocess.foreground_features import Preprocessor

        return Preprocessor.from_sequence(
            sequence,
            library_scale,
            use_plates=use_plates,
            segmentation=self.segmentation(),
            frame_rate=sequence.frame_rate,
            criteria=BlobCriteria.for_upper_body(self.h_torso_cm / 100.0),
            voxel_size=self.voxel_size_m,
            n_threads=n_threads,
            upright=self.upright_views,
            consistent_subject=self.consistent_subject,
            health_limits=self.health_limits(),
        )


@dataclass(frozen=True)
class MatchingConfig:
    """Hierarchical Bayesian exemplar matching (§3.4.3, Appendix A.4)."""

    #: γ_l: grid of interest locations at tree level l (px at the library scale).
    grid_px: tuple[int, ...] = field(default=(6, 3, 1, 1), metadata=meta(unit="px", min=1, max=64))
    #: τ_l: threshold on the posterior (eq. 5) below which search stops at level l.
    tau: tuple[float, ...] = field(default=(0.01, 0.016, 0.02, 0.024), metadata=meta(min=0.0, max=1.0))
    #: Use the level thresholds learned by `mvpose train` (kept ≥ 99 % of training paths) instead of
    #: ``tau`` when the library holds trained likelihoods; the paper's τ_l prune everything with our
    #: priors (docs/matching.md).
    use_trained_tau: bool = True
    #: With trained τ: the share of training paths a level threshold may lose, over all levels (τ_l =
    #: the training paths' (q / L)-quantile posterior at level l).  0 keeps the target the library was
    #: trained with (0.01); a larger q prunes harder: faster, fewer correct leaves (docs/matching.md).
    survival_quantile: float = field(default=0.0, metadata=meta(min=0.0, max=0.9))
    #: Beam: at most this many survivors per tree level and camera (the best by posterior); the paper bounds the
    #: search by τ_l alone (K_PosHyp ≈ 300 000 over its cameras).  A speed/recall trade-off (docs/matching.md).
    #: One number for every level, or a list with one per level: the level-2 survivors set the cost of level 3
    #: (each has about 100 children × locations), so a narrow level-2 beam is the cheap one.
    max_survivors_per_level: int | tuple[int, ...] = field(default=2_000_000, metadata=meta(min=1, max=100_000_000))
    #: u_PosHyp: non-maximum suppression of matches of the same leaf (px).
    u_pos_hyp_px: float = field(default=2.0, metadata=meta(unit="px", min=0.0, max=100.0))


@dataclass(frozen=True)
class CascadeConfig:
    """Pose selection and verification (§3.5–3.6.3, Appendix A.4)."""

    u_pos_sel_cm: float = field(default=1.25, metadata=meta(unit="cm", min=0.0, max=100.0))
    k_pos_sel: int = field(default=30000, metadata=meta(min=1, max=10_000_000))
    u_pos_ver_ex_cm: float = field(default=1.75, metadata=meta(unit="cm", min=0.0, max=100.0))
    k_pos_ver_ex: int = field(default=2000, metadata=meta(min=1, max=1_000_000))
    #: Exemplar verification (§3.6.1): the proposing camera's ray through the match is sampled at this many
    #: depths ("sample 3D points at various depths"; the paper gives neither the count nor the range), evenly
    #: over ± ex_depth_range_m around the point of the ray nearest to the blob's upper-body centre.
    ex_depth_samples: int = field(default=11, metadata=meta(min=1, max=1000))
    ex_depth_range_m: float = field(default=0.5, metadata=meta(unit="m", min=0.0, max=10.0))
    #: Each camera's exemplar is matched within ± this many library pixels of every sample's projection.
    ex_search_px: int = field(default=2, metadata=meta(unit="px", min=0, max=50))
    u_pos_ver_rdr_cm: float = field(default=0.0, metadata=meta(unit="cm", min=0.0, max=100.0))
    k_pos_ver_rdr: int = field(default=800, metadata=meta(min=1, max=100_000))
    k_pos_ver_rdr_opt: int = field(default=50, metadata=meta(min=0, max=100_000))
    #: Front/back twins (mvpose.estimate.facing_twins): the twin of each of this many best exemplar-verified
    #: detections joins rendering verification, and the best candidate of the other facing is optimised as
    #: well, so that each frame scores both facings on equal terms.  0: the paper's cascade.
    facing_twins: int = field(default=0, metadata=meta(min=0, max=100_000))
    #: Arm search (mvpose.estimate.arm_search): each arm of this many best candidates of each facing after the
    #: local optimisation is searched densely against the silhouettes, torso and head held, off the library's
    #: grid; the new arms join the candidates, ranked by eq. 9.  0: the paper's cascade.
    arm_search_hypotheses: int = field(default=0, metadata=meta(min=0, max=1000))
    #: Proposals per arm and hypothesis (the best and its distinct runners-up).
    arm_search_keep: int = field(default=3, metadata=meta(min=1, max=100))
    #: The best of the arm search's proposals by eq. 9 that are refined by the local optimisation (§3.6.3).
    arm_search_optimise: int = field(default=2, metadata=meta(min=0, max=1000))
    #: Each distance of the arm search's silhouette cost is capped at this many px (library scale).
    arm_search_cap_px: float = field(default=5.0, metadata=meta(unit="px", min=0.1, max=1000.0))
    #: Image → rendered half of eq. 9's chamfer: -1 counts every foreground edge pixel of the subject;
    #: a margin ≥ 0 (px, library scale) only those that close to each rendering's bounding box.
    rdr_edge_margin_px: int = field(default=-1, metadata=meta(unit="px", min=-1, max=10_000))
    #: Robust chamfer: each pixel's distance in eq. 9's chamfer (both directions) is capped at this many px
    #: (library scale), so foreground the upper-body model cannot explain (a raised leg, a bystander's
    #: fragment, segmentation noise) costs a bounded amount instead of pulling an arm onto it.  0: the plain
    #: chamfer of the paper.  docs/facing.md gives the measurements.
    rdr_chamfer_truncation_px: float = field(default=0.0, metadata=meta(unit="px", min=0.0, max=1000.0))
    #: Tessellation of each body part for eq. 9's renderings: (latitude bands, longitudes) per superquadric.
    #: The paper does not say.  At the library scale (a few px per part) 8 x 12 is within 0.04 px mean chamfer
    #: of a 32 x 48 mesh (12 x 16: 0.02 px) and renders 1.5x faster (docs/estimate_speed.md).
    rdr_mesh_resolution: tuple[int, int] = field(default=(8, 12), metadata=meta(min=3, max=256))
    #: Local optimisation (§3.6.3, eqs. 13–15): at most this many iterations, or ‖g‖ < epsilon.
    opt_max_iterations: int = field(default=80, metadata=meta(min=1, max=10_000))
    opt_epsilon: float = field(default=1e-4, metadata=meta(min=0.0, max=1.0))
    #: Iterations between re-extractions of the rim vertices (eq. 12 holds them fixed in between).  The paper
    #: does not say.  Every 10 instead of every 5 iterations moves the optimised poses by 0.03° and 0.02 cm on
    #: average (they move 1.8° and 0.9 cm in all) and takes 1.5x less time (docs/estimate_speed.md).
    opt_rim_every: int = field(default=10, metadata=meta(min=1, max=10_000))
    #: Spacing of the surface samples whose rims enter eq. 10 (px at the library scale, where the optimisation
    #: compares them with the DT).  The paper does not say.  One sample per pixel instead of 0.6 (1 cm at
    #: 60 px/m) keeps 37 % of the samples and halves the optimisation's time; the best of the top 10 / 50 after
    #: optimisation moved by 0.01 cm (docs/estimate_speed.md).
    opt_contour_spacing_px: float = field(default=1.0, metadata=meta(unit="px", min=0.05, max=20.0))
    #: μ_g, λ_g of the step-size adaptation (eqs. 14–15).
    opt_mu: float = field(default=0.01, metadata=meta(min=0.0, max=10.0))
    opt_lambda: float = field(default=0.9, metadata=meta(min=0.0, max=1.0))


@dataclass(frozen=True)
class TemporalConfig:
    """Temporal integration (§3.7, Appendix A.5)."""

    window_frames: int = field(default=50, metadata=meta(doc="T", min=1, max=10_000))
    k_traj: int = field(default=500, metadata=meta(doc="K_traj", min=1, max=100_000))
    #: Factor on the observation log-likelihood (eq. 9) in the trellis of eq. 16.  Eq. 9's shape term is
    #: -Σ_c O_c / σ with O_c a per-camera *mean* over ~200 contour pixels, so its spread over a frame's
    #: hypotheses is ~1 nat, against ~100 nats for the seven transition densities of eq. 17: the
    #: trajectories would ignore the images.  Counting the contour's distances as ~60 independent
    #: observations (neighbouring pixels are correlated) balances them; at 20 the trajectories lagged
    #: behind fast arms on footage with four cameras (docs/temporal.md).
    observation_weight: float = field(default=60.0, metadata=meta(min=0.0, max=1e6))
    #: Predictions per frame as a fraction of K_PosVerRdr (the paper: ½, "half as many predictions as detections").
    prediction_fraction: float = field(default=0.5, metadata=meta(min=0.0, max=10.0))
    #: The best this many hypotheses of each frame (by eq. 9) join the next frame's predictions as they are, so
    #: that a good detection the trajectories do not pass through can start a trajectory of its own: without
    #: it, a run that started on a wrong pose keeps it while better detections come and go (docs/temporal.md,
    #: "Carried hypotheses").  0: the paper's predictions only.
    carry_forward: int = field(default=0, metadata=meta(min=0, max=10_000))
    #: Constant-acceleration Kalman filter of the joint tracks (§3.7; the paper gives no values): std of the
    #: white-noise jerk (m/s³) and of each measured coordinate (cm).
    kalman_jerk_sigma: float = field(default=30.0, metadata=meta(unit="m/s^3", min=0.0, max=1e5))
    kalman_measurement_sigma_cm: float = field(default=2.0, metadata=meta(unit="cm", min=0.01, max=100.0))
    #: Seed of the prediction sampling (each frame draws from a generator seeded by (seed, frame), so a resumed
    #: run samples what an uninterrupted one would).
    seed: int = field(default=2012, metadata=meta(min=0, max=2**31 - 1))


@dataclass(frozen=True)
class TextureConfig:
    """Texture model adaptation (§3.8, Appendix A.6)."""

    alpha: float = field(default=0.1, metadata=meta(doc="learning rate, eqs. 18-19", min=0.0, max=1.0))
    start_frame: int = field(default=15, metadata=meta(min=0, max=100_000))
    r_torso_px: int = field(default=32, metadata=meta(unit="px", min=1, max=512))
    r_head_px: int = field(default=16, metadata=meta(unit="px", min=1, max=512))
    r_upper_arm_px: int = field(default=16, metadata=meta(unit="px", min=1, max=512))
    r_lower_arm_px: int = field(default=16, metadata=meta(unit="px", min=1, max=512))
    r_neck_px: int = field(default=8, metadata=meta(unit="px", min=1, max=512))
    r_hand_px: int = field(default=8, metadata=meta(unit="px", min=1, max=512))
    #: Variance (normalised RGB units²) of every texel at its first acquisition (the paper: "user-defined").
    initial_variance: float = field(default=0.01, metadata=meta(min=1e-8, max=10.0))
    #: log p_T = -weight · d_texture (eq. 20) added to the shape log-likelihood of eq. 9.
    weight: float = field(default=1.0, metadata=meta(min=0.0, max=1e4))
    #: The parts whose texture eq. 9's p_T compares (all parts are learned); by default all, as in the paper.
    #: fast.toml, whose arm search re-searches the arms every frame, compares the torso, neck and head only:
    #: arm texels learned from estimates with an arm in the wrong place hold it there against the search
    #: (docs/texture.md).  Without the arm search the arm texels help.
    likelihood_parts: tuple[str, ...] = field(default=PART_NAMES, metadata=meta(choices=PART_NAMES))


@dataclass(frozen=True)
class KeypointsConfig:
    """The optional 2D keypoint cue (``--keypoints2d``; :mod:`mvpose.estimate.keypoint_cue`)."""

    #: Scale of the robust reprojection cost at the subject: a joint this far off costs half its confidence.
    sigma_m: float = field(default=0.05, metadata=meta(unit="m", min=0.001, max=1.0))
    #: Factor of the term against eq. 9's shape log-likelihood (-sum of O_c / 2 px).
    weight: float = field(default=1.0, metadata=meta(min=0.0, max=1e4))
    #: Cost of reading one camera's detections with left and right exchanged (a detector's swap).
    swap_penalty: float = field(default=2.0, metadata=meta(min=0.0, max=1e4))
    #: A camera's frame whose detections fit its previous frame's with left and right exchanged at most this
    #: fraction as far as labelled is relabelled (a detector's swap, followed through its run); 0: never.
    swap_margin: float = field(default=0.5, metadata=meta(min=0.0, max=1.0))
    #: Detected joints below this confidence are not used.
    min_confidence: float = field(default=0.3, metadata=meta(min=0.0, max=1.0))
    #: Reprojection error (full-resolution px) beyond which a view is dropped when triangulating the detections.
    triangulation_px: float = field(default=25.0, metadata=meta(unit="px", min=0.1, max=1e4))


_SCALE_BOUNDS = meta(doc="(lowest, highest) factor on the generic body; equal values fix it", min=0.3, max=2.0)


@dataclass(frozen=True)
class BodyAdaptationConfig:
    """Subject body-shape adaptation from silhouettes (:mod:`mvpose.estimate.body_adaptation`, docs/body_adaptation.md).

    With ``enabled`` the run makes a first pass with the generic body (``first_pass``), fits the scale factors of
    the body to the eq. 9 chamfer of ``frames`` calibration frames (their hypotheses re-optimised, and given arms
    by the arm search, with each candidate body), keeps the fit when its gain is significant, and estimates every
    frame with the adapted body (the library keeps the generic one).  The search: ``sweeps`` over the factors, each a
    grid of ``grid_points`` over its bracket and a golden-section refinement to ``tolerance``; the bounds of each
    factor (1 is the generic body) are (lowest, highest).
    """

    enabled: bool = False
    frames: int = field(default=8, metadata=meta(min=1, max=10_000))
    #: The first pass covers ``frames`` x ``stride`` frames from the run's first (single-frame: every
    #: ``stride``-th frame is a calibration frame).
    stride: int = field(default=12, metadata=meta(unit="frames", min=1, max=100_000))
    hypotheses: int = field(default=3, metadata=meta(min=1, max=1000))
    sweeps: int = field(default=2, metadata=meta(min=1, max=20))
    grid_points: int = field(default=5, metadata=meta(min=3, max=101))
    tolerance: float = field(default=0.02, metadata=meta(min=0.001, max=0.5))
    #: Bounds (lowest, highest) of each factor; equal values fix it.  torso_length explains the hips and thighs
    #: during the fit (and is not applied, ``apply``); torso_size and girth are fixed (fitted from silhouettes
    #: they grew the body to cover foreground that is no upper body, docs/body_adaptation.md).
    torso_length: tuple[float, float] = field(default=(0.8, 2.0), metadata=_SCALE_BOUNDS)
    torso_size: tuple[float, float] = field(default=(1.0, 1.0), metadata=_SCALE_BOUNDS)
    shoulder_width: tuple[float, float] = field(default=(0.5, 1.3), metadata=_SCALE_BOUNDS)
    arm_length: tuple[float, float] = field(default=(0.7, 1.3), metadata=_SCALE_BOUNDS)
    girth: tuple[float, float] = field(default=(1.0, 1.0), metadata=_SCALE_BOUNDS)
    #: Each candidate body's hypotheses also get the arm search (mvpose.estimate.arm_search) before they are
    #: scored, so E(s) compares every body with arms placed for it, not with the generic body's arms refined
    #: locally (which favour the generic body, or one with longer arms).  It uses the ``[cascade] arm_search_*``
    #: settings (also when the main pass has no arm search) and makes each evaluation of E about ten times slower.
    arm_search: bool = True
    #: The adapted body replaces the generic one only when it explains the calibration frames significantly
    #: better: a one-sided paired t-test of the per-frame gain in E over the generic body (the factors not in
    #: ``apply`` at their fitted values for both) at this confidence.  Segmentation that bloats the silhouettes
    #: or legs the fit mistakes for arms make a few frames prefer a larger body; a body that differs from the
    #: generic one shows in most frames.  0 keeps any fit.
    confidence: float = field(default=0.95, metadata=meta(min=0.0, max=0.9999))
    #: With a tracked first pass the calibration frames are ``frames`` of its frames, evenly spread, among those
    #: where the wrists are at least this far above the torso centre (m, world up): an arm away from the body
    #: shows its length and where it leaves the torso against the background, while a hanging arm lies against
    #: the torso and the thighs, and there a longer arm is rewarded for covering foreground that is no arm.
    raised_wrist_m: float = field(default=0.0, metadata=meta(unit="m", min=-2.0, max=2.0))
    #: How many wrists must be that high: 2 (both) or 1 (either).  With one arm raised the other one hangs
    #: against the hips and thighs, and the fit rewards it for reaching them: on the real trial (one arm raised
    #: at a time) E was lowest with arms 1.08 times the generic length where the detections show about 0.9.
    raised_wrists: int = field(default=2, metadata=meta(min=1, max=2))
    #: ...and at least this far apart (s): frames a few hundredths of a second apart show one pose, so they are
    #: one observation of the body, not several (the significance test below takes its frames as independent).
    min_gap_s: float = field(default=0.15, metadata=meta(unit="s", min=0.0, max=3600.0))
    #: Fewer such frames than this: no fit, the generic body is kept.
    min_frames: int = field(default=3, metadata=meta(min=1, max=10_000))
    #: With a tracked first pass and an adapted body, the main pass takes each frame's facing from the first
    #: pass: this many log-likelihood units (eq. 9) are taken from the hypotheses that face the other way than
    #: the first pass's pose of that frame (frames the first pass did not reach are left alone).  The body's
    #: dimensions change the arms; on the trial's rig they also tipped which way a whole run faced.  0: off.
    facing_penalty: float = field(default=1.0, metadata=meta(min=0.0, max=1000.0))
    #: Where the fit's hypotheses come from.  ``tracked``: this run's system with the generic body over the
    #: frames up to the last calibration frame (a results folder of its own, ``OUT/body_first_pass``), each
    #: calibration frame's trajectory pose and its front/back twin; ``single-frame``: the single-frame cascade's
    #: best ``hypotheses`` poses (and the best of the other facing), cheaper but on real footage often turned
    #: round or with the arms elsewhere, which the fit then explains with a wrong body.
    first_pass: str = field(default="tracked", metadata=meta(choices=("tracked", "single-frame")))
    #: The factors the main pass estimates with; the others go back to 1 after the fit.  ``torso_length`` may
    #: be fitted only to explain the hips and thighs in the silhouettes (so the arms are not fitted to them)
    #: and left out here.
    apply: tuple[str, ...] = field(
        default=("shoulder_width", "arm_length"),
        metadata=meta(choices=("torso_length", "torso_size", "shoulder_width", "arm_length", "girth")),
    )

    def bounds(self) -> dict[str, tuple[float, float]]:
        """The bounds of each factor of :class:`~mvpose.estimate.body_adaptation.BodyScales`."""
        names = ("torso_length", "torso_size", "shoulder_width", "arm_length", "girth")
        return {p: tuple(float(v) for v in getattr(self, p)) for p in names}


@dataclass(frozen=True)
class EstimateConfig:
    """Everything ``mvpose estimate`` reads from its configuration file."""

    #: What the system uses (Table 1), or ``detections-only``: the single-frame cascade alone (§3.3–3.6.3), no
    #: temporal integration, predictions or texture; poses.csv is then the best single-frame pose per frame.
    mode: str = field(
        default="full",
        metadata=meta(choices=("shape-detections", "shape-predictions", "full", "detections-only")),
    )
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    matching: MatchingConfig = field(default_factory=MatchingConfig)
    cascade: CascadeConfig = field(default_factory=CascadeConfig)
    temporal: TemporalConfig = field(default_factory=TemporalConfig)
    texture: TextureConfig = field(default_factory=TextureConfig)
    keypoints: KeypointsConfig = field(default_factory=KeypointsConfig)
    body_adaptation: BodyAdaptationConfig = field(default_factory=BodyAdaptationConfig)

    def to_dict(self) -> dict:
        return to_table(self)


def estimate_config_from_dict(table: dict, source: str) -> EstimateConfig:
    config = from_table(EstimateConfig, table, source)
    m = config.matching
    if len(m.grid_px) != len(m.tau):
        raise ConfigError(
            f"{source}: matching.grid_px ({len(m.grid_px)} levels) and matching.tau ({len(m.tau)} levels) must "
            "give one value per tree level"
        )
    beam = m.max_survivors_per_level
    if isinstance(beam, tuple) and len(beam) != len(m.grid_px):
        raise ConfigError(
            f"{source}: matching.max_survivors_per_level gives {len(beam)} values for the {len(m.grid_px)} tree levels "
            f"of matching.grid_px: give one number for every level, or one per level"
        )
    ba = config.body_adaptation
    for name, (lo, hi) in ba.bounds().items():
        if lo > hi:
            raise ConfigError(
                f"{source}: body_adaptation.{name} = [{lo}, {hi}] must be [lowest, highest] with lowest <= highest "
                "(equal values fix that factor)"
            )
    return config


def load_estimate_config(path: str | Path | None) -> EstimateConfig:
    """Load an estimate configuration; None gives the paper's values."""
    if path is None:
        return EstimateConfig()
    return estimate_config_from_dict(read_toml(path), str(path))
