"""``mvpose train``: the learned probability models of §3.4.3, §3.5 and §3.7 from labelled sequences and motion.

Steps (each timed; progress through ``progress(step, done, total)``):

1. *Labelled images* (§3.4.3): every labelled sequence (a sequence folder with
   ``groundtruth.csv``; person 0 is the subject) is pre-processed
   (:class:`mvpose.preprocess.foreground_features.Preprocessor`) on at most
   ``max_frames`` evenly spaced frames; the tracking prior of each frame is set
   to the true root, and a frame whose subject blob lies more than
   ``SUBJECT_GATE_M`` from it is skipped.  Each camera that sees the subject
   gives one labelled image: its distance transform and edges at library
   scale, the true root pixel (:func:`mvpose.estimate.camera_relative.root_pixel`
   in the scaled camera) and the correct leaf
   (:func:`mvpose.train.matching_likelihoods.correct_leaf` of the
   camera-relative true pose); the ROI is the true anchor ± ``roi_half_px``.
2. *Matching likelihoods* of eq. 5 and τ_l:
   :func:`mvpose.train.matching_likelihoods.train_matching_likelihoods`.
3. *Pose-selection PDFs* of eq. 6 on the same images
   (:mod:`mvpose.train.selection_training`): s⁺ = the correct leaf at the true
   location, s⁻ = the other leaves the matcher (with the just-trained
   likelihoods and τ) detects; :meth:`mvpose.models.selection_pdfs.SelectionPdfs.fit`.
4. *Transition model* of eq. 17 (:class:`mvpose.models.transition_model.TransitionModel`): from the subject's
   ground truth of the training sequences and, with ``motion_bvh``, the
   *training* split of the BVH takes (:func:`mvpose.motion.takes.split_takes`),
   retargeted onto the generic body; at ``frame_rate`` (default: the
   sequences' rate).
5. *Output*: the ``models`` section (datasets ``matching.<name>``,
   ``selection.<name>``, ``transition.<name>``) written into the library file
   (rewritten atomically with every other section and attribute kept, plus a
   ``models_provenance`` attribute), or into a separate model file ``out``
   with the same layout, which also records the library's identity so that
   :func:`mvpose.models.trained_models.load_models` refuses it for another
   library (:func:`mvpose.models.trained_models.write_models`).

Train and test sequences must be disjoint (leave-one-out, as the paper):
this module trains on exactly the sequences it is given.
"""

from __future__ import annotations

import datetime as _dt
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mvpose import __version__
from mvpose.errors import LibraryError, MvposeError, SequenceError
from mvpose.models.trained_models import TrainedModels, write_models

Progress = Callable[[str, int, int], None]

#: A frame's subject blob must lie within this ground distance (m) of the true root.
SUBJECT_GATE_M = 0.5


@dataclass(frozen=True, eq=False)
class LabelledImage:
    """One camera view of a labelled frame at library scale (see the module docstring)."""

    sequence: str
    frame: int
    camera: str
    dt: np.ndarray
    edges: np.ndarray
    roi: tuple[int, int, int, int]
    root_xy: np.ndarray
    leaf: int


@dataclass
class TrainReport:
    """What :func:`train_models` produced: the models, where they went, counts and timings."""

    models: TrainedModels
    path: Path
    provenance: dict
    matching_report: dict
    selection_observations: object  # SelectionObservations
    n_images: int
    frames_used: dict[str, int]
    frames_skipped: dict[str, int]
    seconds: dict[str, float] = field(default_factory=dict)


def _step(progress: Progress | None, name: str, done: int, total: int) -> None:
    if progress is not None:
        progress(name, done, total)


# ----------------------------------------------------------------------------- library context
@dataclass
class _Library:
    lib: object
    tree: object
    grid: object
    matcher: object
    renderer: object
    scale: float


def _open_library(path: Path) -> _Library:
    from mvpose.estimate.estimate_config import MatchingConfig
    from mvpose.estimate.hierarchical_matching import matcher_from_library
    from mvpose.library.build import open_library
    from mvpose.library.exemplars import ExemplarRenderer
    from mvpose.library.library_config import library_config_from_dict

    lib = open_library(path)
    for sec in ("grid", "tree"):
        if not lib.has(sec):
            raise LibraryError(f"{path} has no '{sec}' section; rebuild it with `mvpose build-library`")
    config = library_config_from_dict(lib.config, f"{path} (recorded configuration)")
    grid = lib.pose_grid()
    matcher = matcher_from_library(lib, MatchingConfig(), likelihoods=None)
    from mvpose.body.body_model import load_body_model

    renderer = ExemplarRenderer(load_body_model(), config.exemplars)  # open_library checked the body
    return _Library(lib, matcher.tree, grid, matcher, renderer, float(config.exemplars.scale_px_per_m))


# ----------------------------------------------------------------------------- step 1
def labelled_images(
    seq_dir: str | Path, ctx: _Library, *, max_frames: int = 20, roi_half_px: int = 20, progress: Progress | None = None
) -> tuple[list[LabelledImage], int, int, object, float]:
    """Labelled images of one sequence: (images, frames used, frames skipped, ground-truth table, frame rate)."""
    from mvpose.estimate.camera_relative import camera_relative_pose, root_pixel
    from mvpose.preprocess.foreground_features import Preprocessor
    from mvpose.sequence import open_sequence, read_pose_table
    from mvpose.train.matching_likelihoods import correct_leaf

    seq_dir = Path(seq_dir)
    gt_path = seq_dir / "groundtruth.csv"
    if not gt_path.is_file():
        raise SequenceError(
            f"{gt_path} not found: `mvpose train` needs labelled sequences (person 0 of groundtruth.csv is the "
            "subject); drop this sequence from --seqs or add its ground truth"
        )
    seq = open_sequence(seq_dir)
    try:
        gt = read_pose_table(gt_path)
        rows = np.flatnonzero(
            (gt.person == 0) & np.isfinite(gt.pose).all(1) & np.isfinite(gt.root).all(1)
            & (gt.frame >= seq.frames.start) & (gt.frame < seq.frames.stop)
        )  # fmt: skip
        rows = rows[np.argsort(gt.frame[rows], kind="stable")]
        if rows.size == 0:
            raise SequenceError(f"{gt_path}: no frame has a finite pose of person 0 (the subject)")
        if rows.size > max_frames:
            rows = rows[np.unique(np.linspace(0, rows.size - 1, max_frames).round().astype(np.int64))]
        from mvpose.preprocess.blobs import BlobCriteria

        # The same blob criteria as `mvpose estimate`, so training sees the frames estimation will see.
        pre = Preprocessor.from_sequence(seq, ctx.scale, criteria=BlobCriteria.for_upper_body())
        images: list[LabelledImage] = []
        used = skipped = 0
        for k, r in enumerate(rows):
            _step(progress, f"labelled images {seq_dir.name}", k, rows.size)
            frame = int(gt.frame[r])
            pose, root = gt.pose[r], gt.root[r]
            pre.prior_xy = root[:2].copy()
            feats = pre.process(frame, seq.read_frame(frame))
            if not feats.found or np.linalg.norm(feats.subject.ground_xy - root[:2]) > SUBJECT_GATE_M:
                skipped += 1
                continue
            n_before = len(images)
            for cf in feats.cameras:
                if cf is None:
                    continue
                rp = root_pixel(cf.camera, root)[0] - np.array(cf.roi[:2], dtype=np.float64)
                h, w = cf.dt.shape
                if not (0 <= rp[0] < w and 0 <= rp[1] < h):
                    continue
                leaf = int(correct_leaf(ctx.tree, ctx.grid, camera_relative_pose(pose, root, cf.camera))[0])
                c = np.round(rp - ctx.matcher.root_frac).astype(int)
                roi = (c[0] - roi_half_px, c[1] - roi_half_px, c[0] + roi_half_px, c[1] + roi_half_px)
                images.append(LabelledImage(seq_dir.name, frame, cf.name, cf.dt, cf.edges, roi, rp, leaf))
            if len(images) > n_before:
                used += 1
            else:
                skipped += 1
        _step(progress, f"labelled images {seq_dir.name}", rows.size, rows.size)
    finally:
        seq.close()
    return images, used, skipped, gt, float(seq.frame_rate)


# ----------------------------------------------------------------------------- step 4
def _transition_model(tables, motion_bvh, frame_rate: float, progress: Progress | None):
    from mvpose.body.body_model import load_body_model
    from mvpose.models.transition_model import TransitionModel, table_clips

    body = load_body_model()
    clips, takes = [], []
    for name, t in tables:
        clips += table_clips(t, f"groundtruth:{name}")
    if motion_bvh is not None:
        from mvpose.motion.bvh import read_bvh
        from mvpose.motion.retarget import retarget_bvh
        from mvpose.motion.takes import split_takes

        training = split_takes(motion_bvh)[1]
        if not training:
            raise MvposeError(f"{motion_bvh}: no training take (all takes are in benchmark styles); see motion/takes")
        for k, p in enumerate(training):
            _step(progress, "retarget BVH takes", k, len(training))
            clips.append(retarget_bvh(read_bvh(p), body))
            takes.append(p.name)
        _step(progress, "retarget BVH takes", len(training), len(training))
    if not clips:
        raise MvposeError("no motion to train the transition model: the ground truth has no two consecutive frames "
                          "of the subject and no --motion-bvh was given")  # fmt: skip
    _step(progress, "transition model", 0, 1)
    model = TransitionModel.fit(clips, frame_rate, body=body)
    _step(progress, "transition model", 1, 1)
    return model, takes


# ----------------------------------------------------------------------------- orchestration
def train_models(
    library: str | Path,
    seqs,
    *,
    motion_bvh: str | Path | None = None,
    frame_rate: float | None = None,
    max_frames: int = 20,
    max_negatives: int = 50,
    max_survivors: int = 30_000,
    out: str | Path | None = None,
    progress: Progress | None = None,
) -> TrainReport:
    """Train the three models on exactly the sequences ``seqs`` and write them (see the module docstring).

    ``max_survivors``: candidates kept per tree level (the best by posterior) when the trained matcher
    collects the s⁻ detections of step 3; only the best ``max_negatives`` are used, and a large library
    whose trained τ_l let millions through (the lean preset) would otherwise take minutes per image.
    """
    import numba
    import scipy

    from mvpose.models.selection_pdfs import SelectionPdfs
    from mvpose.train.matching_likelihoods import MatchingSample, train_matching_likelihoods
    from mvpose.train.selection_training import LeafExemplars, SelectionObservations, selection_observations

    library = Path(library)
    seqs = [Path(s) for s in seqs]
    if not seqs:
        raise MvposeError("no training sequence given (--seqs)")
    if max_frames < 1:
        raise MvposeError(f"max_frames must be >= 1, got {max_frames}")
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    ctx = _open_library(library)
    for s in seqs:  # fail early, before any slow step
        if not (s / "groundtruth.csv").is_file():
            raise SequenceError(f"{s / 'groundtruth.csv'} not found: `mvpose train` needs labelled sequences; "
                                "drop this sequence from --seqs or add its ground truth")  # fmt: skip
    images: list[LabelledImage] = []
    used, skipped, tables, rates = {}, {}, [], {}
    for s in seqs:
        imgs, u, k, gt, rate = labelled_images(s, ctx, max_frames=max_frames, progress=progress)
        images += imgs
        used[str(s)], skipped[str(s)] = u, k
        tables.append((s.name, gt))
        rates[str(s)] = rate
    if not images:
        raise MvposeError(
            f"no labelled image: the subject was not found near its ground-truth root in any of the "
            f"{sum(skipped.values())} frame(s) tried of {', '.join(map(str, seqs))}"
        )
    seconds["labelled images"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    _step(progress, "matching likelihoods", 0, 1)
    samples = [MatchingSample(im.dt, im.roi, im.root_xy, im.leaf) for im in images]
    try:
        matching, mreport = train_matching_likelihoods(ctx.matcher, samples)
    except ValueError as exc:
        raise MvposeError(f"training the matching likelihoods failed: {exc}") from None
    _step(progress, "matching likelihoods", 1, 1)
    seconds["matching likelihoods"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    trained = ctx.matcher.with_likelihoods(matching, matching.tau_trained)
    trained.max_candidates = min(trained.max_candidates, int(max_survivors))
    leaves = LeafExemplars(ctx.tree, ctx.grid, ctx.renderer)
    parts = []
    for k, im in enumerate(images):
        _step(progress, "selection observations", k, len(images))
        det = trained.match(im.dt, im.roi)
        parts.append(selection_observations(im.edges, leaves, im.leaf, im.root_xy - trained.root_frac, det,
                                            max_negatives))  # fmt: skip
    _step(progress, "selection observations", len(images), len(images))
    obs = SelectionObservations.concatenate(parts)
    n_first = int(ctx.tree.level_offsets[1] - ctx.tree.level_offsets[0])
    selection = SelectionPdfs.fit(obs.positive, obs.negative, obs.negative_ancestor, n_first)
    seconds["selection pdfs"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if frame_rate is None:
        distinct = sorted(set(rates.values()))
        if len(distinct) > 1:
            raise MvposeError(f"the training sequences have different frame rates {distinct}; pass --frame-rate")
        frame_rate = distinct[0]
    transition, takes = _transition_model(tables, motion_bvh, float(frame_rate), progress)
    seconds["transition model"] = time.perf_counter() - t0

    provenance = {
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "sequences": [str(s.resolve()) for s in seqs],
        "frames_used": used,
        "frames_skipped": skipped,
        "labelled_images": len(images),
        "max_frames": int(max_frames),
        "max_survivors": int(max_survivors),
        "motion_bvh": None if motion_bvh is None else str(Path(motion_bvh).resolve()),
        "takes": takes,
        "frame_rate": float(frame_rate),
        "transition_frames": int(transition.n_frames),
        "transition_pairs": int(transition.n_pairs),
        "matching_counts": mreport["counts"],
        "selection_counts": {"positive": int(obs.positive.size), "negative": int(obs.negative.size)},
        "versions": {
            "mvpose": __version__,
            "numpy": np.__version__,
            "numba": numba.__version__,
            "scipy": scipy.__version__,
        },
    }
    models = TrainedModels(matching, selection, transition, provenance)
    t0 = time.perf_counter()
    _step(progress, "write models", 0, 1)
    path = write_models(library, models, out)
    _step(progress, "write models", 1, 1)
    seconds["write"] = time.perf_counter() - t0
    return TrainReport(models, path, provenance, mreport, obs, len(images), used, skipped, seconds)


__all__ = [
    "LabelledImage",
    "TrainReport",
    "labelled_images",
    "train_models",
]
