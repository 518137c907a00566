"""Connected 3D blobs of the carved volume and selection of the subject (§3.3, Appendix A.2).

Blobs are 26-connected components of the occupancy
(:func:`mvpose.preprocess._blob_kernels.label_components`, numbered as ``scipy.ndimage.label`` numbers them).
Per blob the accumulated projection along the up axis (the ground-plane
"mass" image of §3.3: occupied voxels per floor column) gives its mass (m³,
column counts x voxel volume) and its ground position (peak of the smoothed
mass image of the voxels above ``ground_from_m`` = 1 m, refined by a local centroid).  Blobs whose mass,
voxel count or height is too small, or whose lowest voxel is too far above
the floor, are rejected.  ``h_torso`` = 0.70 m (Appendix A.2): voxels below it
are not used for the pose-estimation mask nor for the ground position.

Subject selection (documented rule): without a previous position the blob of
largest mass wins.  With the subject's previous ground position ``prior_xy``
the candidates are the blobs whose ground position lies within ``gate_m``
of it; of these the largest mass wins; when none is inside the gate the
largest blob overall is taken (re-acquisition).  A bystander standing still
elsewhere therefore never replaces a tracked subject, however large.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from mvpose.preprocess._blob_kernels import label_components
from mvpose.preprocess.volume_carving import VoxelGrid, occupied_box

#: Appendix A.2: voxels below this height (metres) are removed for pose estimation.
H_TORSO = 0.70


@dataclass(frozen=True)
class BlobCriteria:
    """Thresholds that make a connected voxel component a 3D blob (§3.3)."""

    min_mass_m3: float = 0.02
    min_voxels: int = 50
    min_height_m: float = 1.0
    max_bottom_m: float = 0.5
    h_torso_m: float = H_TORSO
    #: Only voxels at least this high (m) locate the blob on the ground (torso and head, not raised legs).
    ground_from_m: float = 1.0

    @classmethod
    def for_upper_body(cls, h_torso_m: float = H_TORSO) -> BlobCriteria:
        """The criteria estimation and training use: dark trousers over a light floor are often taken for
        shadow by MOG2, so the legs may be missing from the carved volume; accept blobs that start below the
        torso (h_torso + 0.2 m), not only at the floor."""
        return cls(h_torso_m=h_torso_m, max_bottom_m=max(0.5, h_torso_m + 0.2))


@dataclass(frozen=True, eq=False)
class Blob:
    """One 3D blob; coordinates in metres (world), indices into the grid's (nx, ny, nz) occupancy.

    ``voxels`` (M, 3) int indices of all its voxels; ``upper`` the indices of
    those above ``h_torso``; ``centroid`` (3,) mean of the voxel centres;
    ``bbox`` ((3,), (3,)) world lower/upper corners; ``height`` top of the
    blob above the floor; ``bottom`` its lowest point; ``mass_m3`` the
    accumulated ground-plane mass; ``ground_xy`` (2,) the mass-weighted
    centre of its ground projection above ``ground_from_m`` (all voxels when
    none is that high).
    """

    label: int
    voxels: np.ndarray
    upper: np.ndarray
    centroid: np.ndarray
    bbox: tuple[np.ndarray, np.ndarray]
    height: float
    bottom: float
    mass_m3: float
    ground_xy: np.ndarray

    @property
    def n_voxels(self) -> int:
        return len(self.voxels)


def find_blobs(occupancy: np.ndarray, grid: VoxelGrid, criteria: BlobCriteria | None = None) -> list[Blob]:
    """The accepted blobs of ``occupancy`` (nx, ny, nz), largest mass first."""
    crit = criteria or BlobCriteria()
    occ = np.asarray(occupancy)
    if occ.shape != grid.shape:
        raise ValueError(f"occupancy has shape {occ.shape}, the grid is {grid.shape}")
    box = occupied_box(occ)
    if box is None:
        return []
    start = np.array([sl.start for sl in box])
    labels, n, counts, lo_ijk, hi_ijk = label_components(np.ascontiguousarray(occ[box], dtype=np.uint8))
    s = grid.voxel_size
    k_torso = int(np.ceil(crit.h_torso_m / s - 0.5))  # first layer whose centre is >= h_torso
    blobs = []
    for lab in range(1, n + 1):
        if counts[lab] < crit.min_voxels:
            continue
        mass = counts[lab] * s**3
        slc = tuple(slice(int(a) + o, int(b) + o) for a, b, o in zip(lo_ijk[lab], hi_ijk[lab], start, strict=True))
        bottom = grid.origin[2] + slc[2].start * s
        top = grid.origin[2] + slc[2].stop * s
        if mass < crit.min_mass_m3 or top < crit.min_height_m or bottom > crit.max_bottom_m:
            continue
        local = tuple(slice(sl.start - o, sl.stop - o) for sl, o in zip(slc, start, strict=True))
        ijk = np.argwhere(labels[local] == lab) + np.array([sl.start for sl in slc])
        upper = ijk[ijk[:, 2] >= k_torso]
        centres = grid.index_to_world(ijk)
        # Ground-plane mass image: voxel counts per floor column (accumulated projection along +Z).
        k_ground = int(np.ceil(crit.ground_from_m / s - 0.5))
        use = ijk[ijk[:, 2] >= k_ground]
        use = use if len(use) else ijk
        ground_xy = _ground_position(use, grid)
        lo = np.array([grid.origin[a] + slc[a].start * s for a in range(3)])
        hi = np.array([grid.origin[a] + slc[a].stop * s for a in range(3)])
        blobs.append(
            Blob(lab, ijk, upper, centres.mean(axis=0), (lo, hi), float(top), float(bottom), float(mass), ground_xy)
        )
    blobs.sort(key=lambda b: -b.mass_m3)
    return blobs


def _ground_position(ijk: np.ndarray, grid: VoxelGrid, sigma_m: float = 0.10, radius_m: float = 0.25) -> np.ndarray:
    """Ground position (x, y) of voxels ``ijk``: peak of the smoothed ground-plane mass image, refined by
    the mass-weighted centroid within ``radius_m`` of the peak (robust to clutter attached to the blob)."""
    lo = ijk[:, :2].min(axis=0)
    image = np.zeros(tuple(ijk[:, :2].max(axis=0) - lo + 1), dtype=np.float64)
    np.add.at(image, (ijk[:, 0] - lo[0], ijk[:, 1] - lo[1]), 1.0)
    smooth = ndimage.gaussian_filter(image, sigma_m / grid.voxel_size, mode="constant")
    peak = np.array(np.unravel_index(np.argmax(smooth), smooth.shape))
    ii, jj = np.nonzero(image)
    near = (ii - peak[0]) ** 2 + (jj - peak[1]) ** 2 <= (radius_m / grid.voxel_size) ** 2
    w = image[ii[near], jj[near]]
    centre = np.array([(ii[near] * w).sum(), (jj[near] * w).sum()]) / w.sum() + lo
    return np.asarray(grid.origin[:2]) + (centre + 0.5) * grid.voxel_size


def select_subject(blobs: list[Blob], prior_xy: np.ndarray | None = None, gate_m: float = 0.5) -> Blob | None:
    """The subject's blob by the rule of the module docstring (``None`` when there is no blob)."""
    if not blobs:
        return None
    if prior_xy is not None:
        prior = np.asarray(prior_xy, dtype=np.float64)[:2]
        near = [b for b in blobs if np.linalg.norm(b.ground_xy - prior) <= gate_m]
        if near:
            return max(near, key=lambda b: b.mass_m3)
    return max(blobs, key=lambda b: b.mass_m3)
