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

:class:`SubjectTrack` is the rule for complex environments (``[preprocess] consistent_subject``): the first
pick prefers the blob where the cameras look, and the subject must then stay consistent in size, height
and position; far bystanders, noise blobs and passing objects cannot take over, and a frame without a
consistent candidate has no subject rather than someone else.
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
        blobs.append(blob_of_voxels(lab, ijk, grid, crit))
    blobs.sort(key=lambda b: -b.mass_m3)
    return blobs


def blob_of_voxels(label: int, ijk: np.ndarray, grid: VoxelGrid, criteria: BlobCriteria | None = None) -> Blob:
    """The :class:`Blob` of the voxels ``ijk`` (M, 3) (indices into ``grid``, M > 0) under ``criteria``."""
    crit = criteria or BlobCriteria()
    s = grid.voxel_size
    k_torso = int(np.ceil(crit.h_torso_m / s - 0.5))  # first layer whose centre is >= h_torso
    lo_i, hi_i = ijk.min(axis=0), ijk.max(axis=0) + 1
    bottom = grid.origin[2] + lo_i[2] * s
    top = grid.origin[2] + hi_i[2] * s
    upper = ijk[ijk[:, 2] >= k_torso]
    centres = grid.index_to_world(ijk)
    # Ground-plane mass image: voxel counts per floor column (accumulated projection along +Z).
    k_ground = int(np.ceil(crit.ground_from_m / s - 0.5))
    use = ijk[ijk[:, 2] >= k_ground]
    use = use if len(use) else ijk
    ground_xy = _ground_position(use, grid)
    lo = np.asarray(grid.origin) + lo_i * s
    hi = np.asarray(grid.origin) + hi_i * s
    mass = len(ijk) * s**3
    return Blob(label, ijk, upper, centres.mean(axis=0), (lo, hi), float(top), float(bottom), float(mass), ground_xy)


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


def crop_blob(blob: Blob, grid: VoxelGrid, centre_xy: np.ndarray, radius_m: float, criteria=None) -> Blob:
    """The voxels of ``blob`` within ``radius_m`` (ground distance) of ``centre_xy``, as a blob (``blob`` itself
    when none or all are)."""
    xy = grid.index_to_world(blob.voxels)[:, :2]
    keep = np.linalg.norm(xy - np.asarray(centre_xy, np.float64)[:2], axis=1) <= radius_m
    if not keep.any() or keep.all():
        return blob
    return blob_of_voxels(blob.label, blob.voxels[keep], grid, criteria)


@dataclass
class SubjectTrack:
    """Subject selection that keeps to one person over time: size, height and position must stay consistent.

    Acquisition (no track yet, or lost for ``reacquire_frames`` frames): among the person-like blobs (top
    ``person_height_m``, mass ``person_mass_m3``) the one with the largest mass · exp(-d² / 2σ²), d the ground
    distance to ``centre_xy`` (the point the cameras look at, where the subject acts; σ = ``acquire_sigma_m``)
    or, after a loss, to the last position: a larger bystander further out never wins.  Tracking: the
    candidates are the blobs within the gate of the last position (``gate_m``, grown by ``gate_growth_m`` per
    frame lost); the one of least cost (d / gate)² + (ln(mass / mass_ref) / ln 2)² + ((top - height_ref) /
    0.3 m)² wins, the references following the chosen blobs (exponential average, weight ``adapt``).  A winner
    of more than ``merge_factor`` times the reference mass (a bystander or an object touching the subject) is
    cropped to the voxels within ``crop_radius_m`` of the last position.  With no candidate the frame has no
    subject (None): better no pose than a bystander's.
    """

    centre_xy: np.ndarray | None = None
    gate_m: float = 0.45
    gate_growth_m: float = 0.1
    reacquire_frames: int = 20
    acquire_sigma_m: float = 1.0
    person_height_m: tuple[float, float] = (1.1, 2.4)
    person_mass_m3: tuple[float, float] = (0.03, 1.5)
    merge_factor: float = 1.8
    crop_radius_m: float = 0.45
    adapt: float = 0.2
    criteria: BlobCriteria | None = None
    xy: np.ndarray | None = None
    mass: float = 0.0
    height: float = 0.0
    lost: int = 0

    def person_like(self, blob: Blob) -> bool:
        lo, hi = self.person_height_m
        m_lo, m_hi = self.person_mass_m3
        return lo <= blob.height <= hi and m_lo <= blob.mass_m3 <= m_hi

    def _acquire(self, blobs: list[Blob], near_xy) -> Blob | None:
        people = [b for b in blobs if self.person_like(b)]
        if not people:
            return None
        if near_xy is None:
            return max(people, key=lambda b: b.mass_m3)
        c = np.asarray(near_xy, np.float64)[:2]
        s2 = 2.0 * self.acquire_sigma_m**2
        return max(people, key=lambda b: b.mass_m3 * np.exp(-float(np.sum((b.ground_xy - c) ** 2)) / s2))

    def select(self, blobs: list[Blob], grid: VoxelGrid) -> Blob | None:
        """The subject's blob of this frame (or None), and the track updated with it."""
        if self.xy is None or self.lost >= self.reacquire_frames:
            chosen = self._acquire(blobs, self.centre_xy if self.xy is None else self.xy)
            if chosen is None:
                self.lost += 1
                return None
            self.xy, self.mass, self.height, self.lost = chosen.ground_xy.copy(), chosen.mass_m3, chosen.height, 0
            return chosen
        gate = self.gate_m + self.lost * self.gate_growth_m
        near = [b for b in blobs if np.linalg.norm(b.ground_xy - self.xy) <= gate]
        if not near:
            self.lost += 1
            return None

        def cost(b: Blob) -> float:
            d = float(np.linalg.norm(b.ground_xy - self.xy)) / gate
            m = np.log(max(b.mass_m3, 1e-6) / max(self.mass, 1e-6)) / np.log(2.0)
            h = (b.height - self.height) / 0.3
            return d * d + m * m + h * h

        chosen = min(near, key=cost)
        if chosen.mass_m3 > self.merge_factor * self.mass:
            chosen = crop_blob(chosen, grid, self.xy, self.crop_radius_m, self.criteria)
        a = self.adapt
        self.xy = chosen.ground_xy.copy()
        self.mass = (1 - a) * self.mass + a * chosen.mass_m3
        self.height = (1 - a) * self.height + a * chosen.height
        self.lost = 0
        return chosen
