import cv2
import numpy as np

from mvpose.cameras.pinhole import PinholeCamera
from mvpose.preprocess.blobs import BlobCriteria, find_blobs, select_subject
from mvpose.preprocess.volume_carving import VolumeCarver, VoxelGrid
from mvpose.simulate.camera_rig import look_at_rotation


def _rig(n=4, w=160, h=120):
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        c = np.array([3.5 * np.cos(a), 3.5 * np.sin(a), 2.3])
        R = look_at_rotation(c, np.array([0.0, 0.0, 1.0]))
        K = [[150.0, 0, w / 2 - 0.3], [0, 150.0, h / 2 + 0.2], [0, 0, 1]]
        cams.append(PinholeCamera(f"c{i}", (w, h), K, [-0.05, 0.01, 0.001, -0.001, 0.0], R, -R @ c))
    return cams


def _brute_force_votes(cams, X, masks, value=None):
    """Per voxel centre X: cameras that see it, their foreground hits, and the hits equal to ``value``."""
    hits, seen, equal = (np.zeros(len(X), int) for _ in range(3))
    for cam, m in zip(cams, masks, strict=True):
        uv, _ = cv2.projectPoints(X, cam.rvec, cam.t, cam.K, cam.dist)
        uv = uv.reshape(-1, 2)
        col, row = np.floor(uv[:, 0] + 0.5).astype(int), np.floor(uv[:, 1] + 0.5).astype(int)
        ok = (col >= 0) & (col < cam.width) & (row >= 0) & (row < cam.height) & (cam.depth(X) > 0)
        seen += ok
        hits[ok] += m[row[ok], col[ok]] > 0
        if value is not None:
            equal[ok] += m[row[ok], col[ok]] == value
    return seen, hits, equal


def test_carving_matches_brute_force_projection_of_every_voxel():
    rng = np.random.default_rng(3)
    cams = _rig()
    grid = VoxelGrid.from_bounds((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0), 0.08)
    carver = VolumeCarver(grid, cams, min_views=2, max_misses=1)
    masks = [(rng.random((c.height, c.width)) < 0.8).astype(np.uint8) * 255 for c in cams]
    occ = carver.carve(masks, dilate=False)
    X = grid.centres()
    seen, hits, _ = _brute_force_votes(cams, X, masks)
    expected = (seen >= 2) & (hits >= 2) & (seen - hits <= 1)
    np.testing.assert_array_equal(occ.ravel().astype(bool), expected)
    assert 0 < expected.sum() < len(X)


def test_disputed_pixels_carve_only_where_most_cameras_doubt():
    from mvpose.preprocess._carving_kernels import DISPUTED

    rng = np.random.default_rng(4)
    cams = _rig()
    grid = VoxelGrid.from_bounds((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0), 0.08)
    carver = VolumeCarver(grid, cams, min_views=2, max_misses=1)
    masks = [
        rng.choice(np.array([0, DISPUTED, 255], np.uint8), size=(c.height, c.width), p=[0.1, 0.4, 0.5]) for c in cams
    ]
    occ = carver.carve(masks, dilate=False)
    X = grid.centres()
    seen, hits, doubt = _brute_force_votes(cams, X, masks, DISPUTED)
    expected = (seen >= 2) & (hits >= 2) & (seen - hits <= 1) & (2 * doubt < seen)
    np.testing.assert_array_equal(occ.ravel().astype(bool), expected)
    # Some voxels confirmed by a camera's doubt alone are kept, others (a majority in doubt) are carved.
    assert (expected & (doubt == 1)).any() and (~expected & (hits == seen) & (2 * doubt >= seen)).any()


def test_grid_from_cameras_covers_their_common_view():
    cams = _rig(3)
    grid = VoxelGrid.from_cameras(cams, voxel_size=0.1)
    lo = np.array(grid.origin)
    hi = lo + np.array(grid.shape) * grid.voxel_size
    assert np.all(lo[:2] < 0) and np.all(hi[:2] > 0) and hi[2] >= 2.2 - 1e-9
    assert np.all(hi[:2] - lo[:2] < 6.5)


def _box(occ, lo, hi):
    occ[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] = 1


def test_blobs_reject_small_and_floating_components_and_locate_the_person():
    grid = VoxelGrid.from_bounds((-2.0, -2.0, 0.0), (2.0, 2.0, 2.2), 0.05)
    occ = np.zeros(grid.shape, np.uint8)
    _box(occ, (30, 38, 0), (38, 46, 36))  # person-sized column: x 1.5..1.9 -> centre x = -0.5+..., 1.8 m tall
    _box(occ, (60, 60, 20), (68, 68, 40))  # floating 1.0..2.0 m: too far from the floor
    _box(occ, (5, 5, 0), (7, 7, 4))  # small clutter
    blobs = find_blobs(occ, grid, BlobCriteria())
    assert len(blobs) == 1
    b = blobs[0]
    np.testing.assert_allclose(b.ground_xy, [-2.0 + 34 * 0.05, -2.0 + 42 * 0.05], atol=0.2 * 0.05)  # box centre
    assert abs(b.height - 1.8) < 1e-9 and b.bottom == 0.0
    np.testing.assert_allclose(b.mass_m3, 8 * 8 * 36 * 0.05**3)
    assert b.upper[:, 2].min() * 0.05 + 0.025 >= 0.70 and len(b.upper) == 8 * 8 * (36 - 14)


def test_tracking_prior_keeps_the_subject_against_a_larger_bystander():
    grid = VoxelGrid.from_bounds((-2.0, -2.0, 0.0), (2.0, 2.0, 2.2), 0.05)
    occ = np.zeros(grid.shape, np.uint8)
    _box(occ, (10, 10, 0), (16, 16, 34))  # subject
    _box(occ, (60, 60, 0), (72, 72, 36))  # larger, standing-still bystander
    blobs = find_blobs(occ, grid)
    subject, bystander = sorted(blobs, key=lambda b: b.mass_m3)
    assert select_subject(blobs) is bystander  # no prior: largest mass
    assert select_subject(blobs, subject.ground_xy + 0.05) is subject
    assert select_subject(blobs, np.array([0.0, 0.0]), gate_m=0.3) is bystander  # nothing in the gate
    assert select_subject([], None) is None


def test_a_camera_without_signal_neither_confirms_nor_vetoes():
    rng = np.random.default_rng(4)
    cams = _rig()
    grid = VoxelGrid.from_bounds((-1.0, -1.0, 0.0), (1.0, 1.0, 2.0), 0.08)
    carver = VolumeCarver(grid, cams, min_views=2, max_misses=0)
    masks = [(rng.random((c.height, c.width)) < 0.9).astype(np.uint8) * 255 for c in cams]
    three = VolumeCarver(grid, cams[1:], min_views=2, max_misses=0).carve(masks[1:], dilate=False)
    np.testing.assert_array_equal(carver.carve([None, *masks[1:]], dilate=False), three)
    assert not carver.carve([None, None, None, masks[3]], dilate=False).any()  # one view confirms nothing


def test_blank_frames_are_recognised():
    from mvpose.preprocess.background_model import is_blank

    rng = np.random.default_rng(5)
    assert is_blank(np.zeros((48, 64, 3), np.uint8)) and is_blank(np.full((48, 64, 3), 200, np.uint8))
    assert is_blank(np.clip(100 + rng.normal(0, 0.8, (48, 64, 3)), 0, 255).astype(np.uint8))
    assert not is_blank(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))


def test_dilation_equals_scipys_6_connected_binary_dilation():
    from scipy import ndimage

    from mvpose.preprocess import _carving_kernels as _k

    rng = np.random.default_rng(3)
    for shape, density, iterations in [((7, 5, 9), 0.05, 1), ((12, 10, 8), 0.02, 2), ((4, 4, 4), 0.3, 3)]:
        vol = (rng.random(shape) < density).astype(np.uint8) * rng.integers(1, 255, shape).astype(np.uint8)
        vol[0, 0, 0] = 1  # a voxel on the border: growth past the array is dropped, as scipy's border value 0
        want = ndimage.binary_dilation(vol, iterations=iterations)
        got = vol.copy()
        _k.dilate_6(got, iterations)
        assert got.dtype == np.uint8 and set(np.unique(got)) <= {0, 1}
        np.testing.assert_array_equal(got.astype(bool), want)


def test_occupied_box_bounds_the_nonzero_voxels():
    from mvpose.preprocess.volume_carving import occupied_box

    rng = np.random.default_rng(4)
    assert occupied_box(np.zeros((5, 6, 7), np.uint8)) is None
    for _ in range(20):
        occ = np.zeros((9, 8, 7), np.uint8)
        n = int(rng.integers(1, 6))
        idx = tuple(rng.integers(0, s, n) for s in occ.shape)
        occ[idx] = rng.integers(1, 255, n)
        pad = int(rng.integers(0, 3))
        ijk = np.argwhere(occ)
        want = tuple(
            slice(max(0, int(ijk[:, a].min()) - pad), min(occ.shape[a], int(ijk[:, a].max()) + 1 + pad))
            for a in range(3)
        )
        assert occupied_box(occ, pad=pad) == want
        assert occupied_box(occ.astype(bool), pad=pad) == want
