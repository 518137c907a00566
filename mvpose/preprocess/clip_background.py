"""Two-pass background plates learned from a clip in which the subject is always in view (§3.3).

Pass 1 (per camera, per pixel): the samples' brightness is normalised to their
median (a global light change would make every pixel "move"), then the
temporal median of ``n_samples`` frames spread over the clip, then motion
rejection: samples that differ from it by more than ``motion_threshold`` (grey
levels, any channel) are dropped and the median is recomputed from the
remaining, stable, samples.  A subject who keeps still over part of a pixel
leaves a ghost in this estimate.

Pass 2 (multi-view, two rounds): each sample's foreground is carved into a
voxel volume (:mod:`mvpose.preprocess.volume_carving`); around every 3D
component a vertical person cylinder is excluded from that sample, and each
pixel's plate value becomes the median of the samples in which no cylinder
covers it (and which pass 1 calls stable).  Round 1's foreground is what
moved against the pass-1 median, often the arms alone, so its cylinders are
wide (``person_radius_m``) and tall (``person_top_m``): the still torso beside
a waving arm is excluded too.  A sample in which nothing moved takes the
cylinders of its nearest samples (a still subject is where they were).  Round
2's foreground is against round 1's plates, so its blobs are whole bodies:
cylinders of ``body_radius_m`` up to each blob's top.

Pixels covered in almost every sample (fewer than ``min_clear`` clear samples:
the subject stands there for the whole clip) cannot be learned.  The pass-1
value there is background, or the still subject (the ghost that would hide
them in every frame).  Where it differs from an inpainted fill (Telea, from
the revealed plate around) it is a ghost candidate; the candidates of all
cameras are carved strictly, and only candidates that are the image of a
carved voxel take the fill: the subject stands in 3D, whereas a fill that
cannot continue a pillar edge is a candidate in one camera only, where the
pass-1 value (the real background) stays.  The fill is only a guess, so these
*unseen* pixels are returned too: per frame they are labelled by colour
(:mod:`mvpose.preprocess.unseen_background`), not by their difference to it.

Why not MOG2 warmed over the clip: a mixture learns whatever a pixel shows
most often, so a subject who stays in one place for most of the clip (the
shared real trial) is learned as background.  Measured on
``configs/sim/no_plate.toml`` (4 cameras, 1.7 s, the subject waving in place,
tiny library, fast preset, full system): with the blob-exclusion pass 2 of
before, 151 of 204 frames lost the subject and the rest were 36 cm off; with
the cylinders and the multi-view fill every frame is found, 11.9 cm on the
"reach" sequence (6.2 cm with the true plates; the tiny library fails the
other sequence, "gestures", with plates too: 28 cm with, 49 cm without).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera


def masked_median(samples: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel median over axis 0 of ``samples`` (S, H, W, 3) uint8 where ``valid`` (S, H, W).

    Returns (median (H, W, 3) uint8, count (H, W) of valid samples); pixels
    without a valid sample get the plain median (``np.median(...).astype(np.uint8)``).
    For an even count the lower middle value is taken.  A numba kernel
    (:func:`~mvpose.preprocess._clip_background_kernels.temporal_medians`): 4-5x
    faster than sorting the stack with numpy, the same values.
    """
    from mvpose.preprocess._clip_background_kernels import temporal_medians

    samples = np.ascontiguousarray(samples, dtype=np.uint8)
    valid = np.ascontiguousarray(valid, dtype=np.bool_)
    if samples.ndim != 4 or valid.shape != samples.shape[:3]:
        raise ValueError(f"masked_median: samples (S, H, W, C) and valid (S, H, W), got {samples.shape}, {valid.shape}")
    out = np.empty(samples.shape[1:], np.uint8)
    count = np.empty(samples.shape[1:3], np.int64)
    temporal_medians(samples, valid, out, count)
    return out, count


def moved(samples: np.ndarray, plate: np.ndarray, threshold: float) -> np.ndarray:
    """(S, H, W) bool: the pixels of ``samples`` (S, H, W, 3) uint8 that differ from ``plate`` (H, W, 3) uint8 by
    at least ``threshold`` grey levels in some channel (a numba kernel; numpy's int16 difference, exactly)."""
    from mvpose.preprocess._clip_background_kernels import moved_pixels

    samples = np.ascontiguousarray(samples, dtype=np.uint8)
    plate = np.ascontiguousarray(plate, dtype=np.uint8)
    if samples.ndim != 4 or plate.shape != samples.shape[1:]:
        raise ValueError(f"moved: samples (S, H, W, C) and plate (H, W, C), got {samples.shape}, {plate.shape}")
    out = np.empty(samples.shape[:3], np.bool_)
    moved_pixels(samples, plate, float(threshold), out)
    return out


def _sample_indices(frames: range, n_samples: int) -> list[int]:
    n = len(frames)
    k = min(n, max(3, int(n_samples)))
    return sorted({frames[round(i)] for i in np.linspace(0, n - 1, k)})


def normalise_gains(samples: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``samples`` (S, H, W, 3) uint8 scaled so that each one's median grey ratio to ``reference`` is 1.

    A global brightness change (lights, auto exposure) otherwise makes every pixel of a sample "move".
    """
    ref = reference.astype(np.float32).mean(axis=-1) + 1.0
    out = np.empty_like(samples)
    for s in range(samples.shape[0]):
        grey = samples[s].astype(np.float32).mean(axis=-1) + 1.0
        gain = float(np.median(grey / ref))
        if 0.2 < gain < 5.0 and abs(gain - 1.0) >= 0.02:
            out[s] = np.clip(samples[s].astype(np.float32) / gain, 0, 255).astype(np.uint8)
        else:
            out[s] = samples[s]
    return out


def cylinder_mask(camera: PinholeCamera, ground_xy, radius_m: float, z0: float, z1: float) -> np.ndarray:
    """uint8 mask (255 inside) of the image of a vertical cylinder (world m) in ``camera``.

    The image of a convex solid is convex, so it is the convex hull of the projected rims (points behind
    the camera are dropped; an empty mask when none is in front).
    """
    import cv2

    a = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    ring = np.stack([ground_xy[0] + radius_m * np.cos(a), ground_xy[1] + radius_m * np.sin(a)], axis=1)
    pts = np.concatenate([np.column_stack([ring, np.full(len(a), z)]) for z in (z0, z1)])
    mask = np.zeros((camera.height, camera.width), np.uint8)
    pts = pts[camera.depth(pts) > 0.05]
    if len(pts) < 3:
        return mask
    uv = camera.project(pts)
    uv = uv[np.isfinite(uv).all(axis=1)]
    if len(uv) < 3:
        return mask
    lim = 4.0 * max(camera.width, camera.height)
    hull = cv2.convexHull(np.clip(uv, -lim, lim).astype(np.float32)).round().astype(np.int32)
    cv2.fillConvexPoly(mask, hull, 255)
    return mask


@dataclass(frozen=True, eq=False)
class ClipLearning:
    """What the two-pass model learned from a clip, per processing camera (see :func:`learn_clip`).

    ``plates`` BGR uint8 plates; ``unseen`` bool masks of the pixels left to the per-frame colour cut (empty
    unless the subject moved); ``hidden`` bool masks of the pixels fewer than ``min_clear`` samples showed
    clear of people (their plate value is a guess); ``samples`` the (S, H, W, 3) brightness-normalised
    samples and ``valid`` (S, H, W) where each showed the scene: stable and clear of every person cylinder.
    """

    plates: list[np.ndarray]
    unseen: list[np.ndarray]
    hidden: list[np.ndarray]
    samples: list[np.ndarray]
    valid: list[np.ndarray]


def learn_plates(seq, cameras: list[PinholeCamera], config, **kwargs) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Background plates learned from ``seq``'s frames, and the pixels no sample revealed: the ``plates`` and
    ``unseen`` of :func:`learn_clip` (same arguments)."""
    learned = learn_clip(seq, cameras, config, **kwargs)
    return learned.plates, learned.unseen


def learn_clip(
    seq,
    cameras: list[PinholeCamera],
    config,
    n_samples: int = 40,
    grid=None,
    motion_threshold: float = 25.0,
    min_clear: int = 3,
    person_radius_m: float = 0.45,
    body_radius_m: float = 0.3,
    person_top_m: float = 1.9,
    max_person_mass_m3: float = 4.0,
    min_drift_m: float = 0.2,
    n_threads: int = 1,
) -> ClipLearning:
    """Background plates learned from ``seq``'s frames, the pixels no sample revealed, and the samples: a
    :class:`ClipLearning`.

    Plates and unseen masks: per processing camera a BGR uint8 plate at its size and a bool mask of the
    pixels that fewer than ``min_clear`` samples showed clear of the subject (their plate value is a fill),
    empty unless the subject moved at least ``min_drift_m`` over the clip (:func:`subject_drift_m` of
    pass 2's first round): a subject in place hides the same pixels all the time, and there the fill is
    the better guess than a per-frame colour cut.

    ``cameras`` are the processing-resolution cameras; ``config`` a
    :class:`~mvpose.preprocess.background_model.SegmentationConfig`.  Pass 2 excludes, in each sample, a
    vertical cylinder (``person_radius_m``, floor to ``person_top_m``) around every moving 3D component
    (even an arm alone: the still torso beside it is then excluded too); a sample whose moving volume
    exceeds ``max_person_mass_m3`` (a scene-wide change) is left out entirely; components smaller than a
    quarter of a sample's largest (flicker, a bystander's small movement) get no cylinder.  ``n_threads``:
    the cameras' medians and plates computed side by side (the same plates).
    """
    import cv2

    from mvpose.preprocess.blobs import BlobCriteria
    from mvpose.preprocess.processing_resolution import reduce_image
    from mvpose.preprocess.volume_carving import VolumeCarver, VoxelGrid
    from mvpose.thread_jobs import map_cameras

    indices = _sample_indices(range(seq.n_frames), n_samples)  # the whole clip, not just the selected frames

    # Pass 1, per camera (each on its own frame source): the sampled frames, brightness-normalised, their
    # median, then the median of the stable samples.
    def pass_1(c: int):
        stack = np.empty((len(indices), cameras[c].height, cameras[c].width, 3), np.uint8)
        for s, index in enumerate(indices):
            stack[s] = reduce_image(seq.read_camera(c, index), cameras[c])
        normalised = normalise_gains(stack, np.median(stack, axis=0).astype(np.uint8))
        med = np.median(normalised, axis=0).astype(np.uint8)
        ok = ~moved(normalised, med, motion_threshold)
        return normalised, ok, masked_median(normalised, ok)[0]

    first = map_cameras(pass_1, len(cameras), n_threads)
    samples = [f[0] for f in first]
    stable = [f[1] for f in first]
    plates1 = [f[2] for f in first]
    # Pass 2, twice: exclude a person-sized cylinder around every moving 3D component of every sample.
    # The first round sees only what moved (often the arms alone, off the body's axis); the second
    # round's foreground is against the first round's plates, which hold less of the subject, so its
    # blobs are whole bodies and their cylinders sit on the body.
    grid = grid or VoxelGrid.from_cameras(cameras, voxel_size=0.05)
    carver = VolumeCarver(grid, cameras, dilation=2)
    k = max(cameras[0].size) / 640.0
    close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * round(3 * k) + 1,) * 2)
    moving = BlobCriteria(min_mass_m3=0.004, min_voxels=20, min_height_m=0.5, max_bottom_m=2.0, ground_from_m=0.0)
    foreground = [~ok for ok in stable]
    for whole_bodies in (False, True):
        # Round 2 knows the bodies: cylinders end at the blob's top, not at person_top_m (a fill that reaches
        # above the head is never exact, and what it gets wrong there looks like a raised arm).
        clear, track = _clear_of_people(
            foreground,
            cameras,
            carver,
            grid,
            moving,
            close,
            body_radius_m if whole_bodies else person_radius_m,
            None if whole_bodies else person_top_m,
            max_person_mass_m3,
        )
        parts = map_cameras(
            lambda c, clear=clear: _plate(samples[c], clear[c] & stable[c], plates1[c], min_clear, motion_threshold, k),
            len(cameras),
            n_threads,
        )
        plates = _fill_still_subject([p[:3] for p in parts], cameras, grid)
        if not whole_bodies:
            drift = subject_drift_m(track)
        foreground = map_cameras(
            lambda c, plates=plates: moved(samples[c], plates[c], motion_threshold), len(cameras), n_threads
        )
    # A subject who stays in place hides the same pixels in every frame: their fill is the best guess, and a
    # colour cut there takes the parts that look like the background nearby (a head against a grey wall) for
    # background.  One who moved on (the shared real trial: 0.4 m) was elsewhere at times, and the fill where
    # he stood most of the clip is a ghost beside him then: those pixels are left to the colour cut.
    hidden = [p[3] for p in parts]
    valid = [clear[c] & stable[c] for c in range(len(cameras))]
    unseen = [np.zeros(h.shape, bool) for h in hidden] if drift < min_drift_m else hidden
    return ClipLearning(plates, unseen, hidden, samples, valid)


def _clear_of_people(foreground, cameras, carver, grid, criteria, close, radius_m, top_m, max_mass_m3):
    """Per camera (S, H, W) bool: the sample pixels outside every person cylinder (see :func:`learn_plates`).

    ``top_m``: cylinder top (m), at least; None: each blob's own top.
    """
    import cv2

    from mvpose.preprocess.blobs import find_blobs

    n = foreground[0].shape[0]
    grow_m = 0.5 * carver.dilation * grid.voxel_size  # blob tops include the carver's dilation
    people: list[list[tuple[np.ndarray, float]] | None] = []
    for s in range(n):
        masks = [
            cv2.morphologyEx(np.where(fg[s], np.uint8(255), np.uint8(0)), cv2.MORPH_CLOSE, close) for fg in foreground
        ]
        blobs = find_blobs(carver.carve(masks), grid, criteria)  # largest first
        if blobs and blobs[0].mass_m3 > max_mass_m3:
            people.append(None)  # a scene-wide change: this sample is left out
        else:
            # The subject's moving parts, not every flicker: components of at least a quarter of the largest.
            blobs = [b for b in blobs if b.mass_m3 >= 0.25 * blobs[0].mass_m3]
            people.append(
                [
                    (b.ground_xy, min(float(b.height) - grow_m, 2.3) if top_m is None else max(top_m, b.height))
                    for b in blobs
                ]
            )
    found = [s for s, p in enumerate(people) if p]
    clear = [np.ones(fg.shape, dtype=bool) for fg in foreground]
    for s in range(n):
        here = people[s]
        if here is None:
            for c in range(len(cameras)):
                clear[c][s] = False
            continue
        if not here and found:
            # Nothing moved in this sample: a still subject is where they were in the nearest samples.
            d = np.abs(np.array(found) - s)
            here = [q for j in np.flatnonzero(d == d.min()) for q in people[found[j]]]
        for xy, top in here:
            for c, cam in enumerate(cameras):
                clear[c][s] &= cylinder_mask(cam, xy, radius_m, 0.0, top) == 0
    track = [p[0][0] if p else None for p in people]
    return clear, track


def subject_drift_m(track) -> float:
    """Ground distance (m) between the subject's median position over the first and the last third of the clip.

    ``track``: per sample the (2,) ground position of the largest moving component, or None.  0 when
    either third has no position.
    """
    n = len(track)
    first = [p for p in track[: max(1, n // 3)] if p is not None]
    last = [p for p in track[n - max(1, n // 3) :] if p is not None]
    if not first or not last:
        return 0.0
    return float(np.linalg.norm(np.median(first, axis=0) - np.median(last, axis=0)))


def _plate(samples, valid, plate1, min_clear, threshold, k):
    """One camera's plate parts: (plate, fill, candidates, hidden).

    ``plate``: the median of the ``valid`` samples, the pass-1 value ``plate1`` where a pixel was never
    revealed (fewer than ``min_clear`` valid samples); ``fill``: the plate with those pixels inpainted from
    the revealed surroundings; ``candidates``: never-revealed pixels whose pass-1 value differs from the
    fill, i.e. where the pass-1 value may be the still subject (or where the fill is wrong); ``hidden``:
    the never-revealed pixels.
    """
    import cv2

    plate, count = masked_median(samples, valid)
    hidden = count < min_clear
    if hidden.all():
        return plate1, plate1, np.zeros(hidden.shape, bool), hidden
    plate = np.where(hidden[..., None], plate1, plate)
    if not hidden.any():
        return plate, plate, hidden, hidden
    fill = cv2.inpaint(plate, hidden.astype(np.uint8), max(3.0, 5.0 * k), cv2.INPAINT_TELEA)
    blur = (2 * round(2 * k) + 1,) * 2
    diff = np.abs(cv2.GaussianBlur(plate1, blur, 0).astype(np.int16) - cv2.GaussianBlur(fill, blur, 0)).max(axis=-1)
    return plate, fill, hidden & (diff >= threshold), hidden


def _fill_still_subject(parts, cameras, grid):
    """Plates with the still subject replaced by the fill, where the cameras agree that it is there.

    A ghost candidate of one camera is kept only where it is the image of a voxel that is a candidate in
    every camera (strict carving): the subject stands in 3D, while a wrong fill (a pillar edge the
    inpainting cannot continue) is a candidate of one camera only, and the pass-1 value, which is the
    real background there, stays.
    """
    from mvpose.preprocess.volume_carving import VolumeCarver, reproject_voxels

    candidates = [np.where(cand, np.uint8(255), np.uint8(0)) for _, _, cand in parts]
    carver = VolumeCarver(grid, cameras, max_misses=0, dilation=1)
    occ = carver.carve(candidates)
    points = grid.index_to_world(np.argwhere(occ))
    plates = []
    for c, (plate, fill, cand) in enumerate(parts):
        if not cand.any() or len(points) == 0:
            plates.append(plate)
            continue
        still = cand & (reproject_voxels(points, grid.voxel_size, cameras[c]) != 0)
        out = plate.copy()
        out[still] = fill[still]
        plates.append(out)
    return plates
