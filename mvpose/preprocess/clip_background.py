"""Two-pass background plates learned from a clip in which the subject is always in view (§3.3).

Pass 1 (per camera, per pixel): temporal median of ``n_samples`` frames spread
over the clip, then motion rejection: samples that differ from it by more
than ``motion_threshold`` (grey levels, any channel) are dropped and the
median is recomputed from the remaining, stable, samples.  A subject who keeps
still over part of a pixel leaves a ghost in this estimate.

Pass 2 (multi-view): each sample's foreground against the pass-1 plates is
carved into a voxel volume (:mod:`mvpose.preprocess.volume_carving`), every
accepted 3D blob (:mod:`mvpose.preprocess.blobs`) is dilated and re-projected,
and each pixel's plate value becomes the median of the samples in which no
blob covers it (and which pass 1 calls stable).  Pixels that are covered in
almost every sample keep the pass-1 value.  Why not MOG2 warmed over the
clip: a mixture learns whatever a pixel shows most often, so a subject who
stays in one place for most of the clip (the shared real trial) is learned as
background, exactly the ghost that pass 2 removes by geometry.  Measured on
that trial: pass 1 alone leaves the subject's frame-0 pose in the plates when
learned from 20 frames; pass 2 over 40 frames of the whole clip gives plates
without the subject (a blob in each of the first 20 frames, ground steps < 6 cm).
"""

from __future__ import annotations

import numpy as np

from mvpose.cameras.pinhole import PinholeCamera


def masked_median(samples: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel median over axis 0 of ``samples`` (S, H, W, 3) uint8 where ``valid`` (S, H, W).

    Returns (median (H, W, 3) uint8, count (H, W) of valid samples); pixels
    without a valid sample get the plain median.  For an even count the lower
    middle value is taken.
    """
    s = samples.astype(np.int16)
    s[~valid] = 32767
    s.sort(axis=0)
    count = valid.sum(axis=0)
    k = np.maximum(count - 1, 0) // 2
    med = np.take_along_axis(s, np.broadcast_to(k[None, :, :, None], (1, *s.shape[1:])), axis=0)[0]
    plain = np.median(samples, axis=0).astype(np.uint8) if not count.all() else None
    out = med.astype(np.uint8)
    if plain is not None:
        out[count == 0] = plain[count == 0]
    return out, count


def _sample_indices(frames: range, n_samples: int) -> list[int]:
    n = len(frames)
    k = min(n, max(3, int(n_samples)))
    return sorted({frames[round(i)] for i in np.linspace(0, n - 1, k)})


def learn_plates(
    seq,
    cameras: list[PinholeCamera],
    config,
    n_samples: int = 40,
    grid=None,
    motion_threshold: float = 25.0,
    min_clear: int = 3,
) -> list[np.ndarray]:
    """Background plates (BGR uint8 at each processing camera's size) learned from ``seq``'s frames.

    ``cameras`` are the processing-resolution cameras; ``config`` a
    :class:`~mvpose.preprocess.background_model.SegmentationConfig`.
    """
    import cv2

    from mvpose.preprocess.background_model import reduce_image
    from mvpose.preprocess.blobs import BlobCriteria, find_blobs
    from mvpose.preprocess.foreground_features import reproject_voxels
    from mvpose.preprocess.volume_carving import VolumeCarver, VoxelGrid

    indices = _sample_indices(range(seq.n_frames), n_samples)  # the whole clip, not just the selected frames
    samples = [np.empty((len(indices), c.height, c.width, 3), np.uint8) for c in cameras]
    for s, index in enumerate(indices):
        for c, image in enumerate(seq.read_frame(index)):
            samples[c][s] = reduce_image(image, cameras[c])
    # Pass 1: median, then the median of the stable samples.
    stable, plates1 = [], []
    for c in range(len(cameras)):
        med = np.median(samples[c], axis=0).astype(np.uint8)
        dev = np.abs(samples[c].astype(np.int16) - med[None]).max(axis=-1)
        ok = dev < motion_threshold
        plate, _ = masked_median(samples[c], ok)
        stable.append(ok)
        plates1.append(plate)
    # Pass 2: exclude the re-projected 3D blobs of every sample.
    grid = grid or VoxelGrid.from_cameras(cameras, voxel_size=0.05)
    carver = VolumeCarver(grid, cameras, dilation=2)
    k = max(cameras[0].size) / 640.0
    close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * round(3 * k) + 1,) * 2)
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * round(6 * k) + 1,) * 2)
    criteria = BlobCriteria(min_height_m=0.5)
    plates = []
    clear = [np.ones(s.shape[:3], dtype=bool) for s in samples]
    for s in range(len(indices)):
        masks = []
        for c in range(len(cameras)):
            m = np.where(~stable[c][s], np.uint8(255), np.uint8(0))
            masks.append(cv2.morphologyEx(m, cv2.MORPH_CLOSE, close))
        occ = carver.carve(masks)
        for blob in find_blobs(occ, grid, criteria):
            for c, cam in enumerate(cameras):
                cover = reproject_voxels(grid.index_to_world(blob.voxels), grid.voxel_size, cam)
                clear[c][s] &= cv2.dilate(cover, grow) == 0
    for c in range(len(cameras)):
        valid = clear[c] & stable[c]
        plate, count = masked_median(samples[c], valid)
        plate[count < min_clear] = plates1[c][count < min_clear]
        plates.append(plate)
    return plates
