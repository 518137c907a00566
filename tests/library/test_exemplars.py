import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import forward_kinematics
from mvpose.library import _exemplar_kernels as _k
from mvpose.library.exemplars import (
    ContourSet,
    ExemplarRenderer,
    PoseArraySource,
    chamfer_matrix,
    chamfer_pairs,
    directed_chamfer,
)
from mvpose.library.library_config import ExemplarConfig
from mvpose.render.edges import silhouette_edges
from mvpose.render.rasterize import render_silhouette
from tests.library.naive_exemplars import directed, edt, exact_chamfer, random_poses


@pytest.fixture(scope="module")
def model():
    return load_body_model()


@pytest.fixture(scope="module")
def renderer(model):
    return ExemplarRenderer(model, replace(ExemplarConfig(), dt_dtype="float32", max_contour_points=64))


@pytest.fixture(scope="module")
def poses():
    return random_poses(np.random.default_rng(3), 12)


def test_camera_looks_from_plus_x_at_the_root(renderer):
    cam = renderer.camera
    el = math.radians(ExemplarConfig().elevation_deg)
    assert np.allclose(cam.view_direction, [-math.cos(el), 0.0, -math.sin(el)])
    w, h = renderer.image_size
    assert np.allclose(cam.project(np.zeros(3)), [(w - 1) / 2, (h - 1) / 2])


def test_masks_equal_render_silhouette(model, renderer, poses):
    masks = renderer.masks(poses)
    fk = forward_kinematics(model, poses, np.zeros((len(poses), 3)))
    for i in range(len(poses)):
        ref = render_silhouette(renderer.mesh, fk.part_transforms[i], renderer.camera).mask
        assert np.array_equal(masks[i], ref)


def test_masks_from_one_polygon_per_part_equal_the_triangle_z_buffer_over_many_poses(model, renderer):
    """The exemplars' silhouettes come from the polygon fill (BodyMesh.edge_table); the library's contours,
    DTs and trained models all rest on them being the triangles' pixels."""
    assert renderer.mesh.edge_table is not None
    poses = random_poses(np.random.default_rng(8), 300)
    masks = renderer.masks(poses)
    fk = forward_kinematics(model, poses, np.zeros((len(poses), 3)))
    for i in range(len(poses)):
        np.testing.assert_array_equal(
            masks[i], render_silhouette(renderer.mesh, fk.part_transforms[i], renderer.camera).mask
        )


def test_contour_points_lie_on_the_silhouette_edge_and_cover_it(renderer, poses):
    masks = renderer.masks(poses)
    contours = renderer.contours(poses)
    assert len(contours) == len(poses)
    for i in range(len(poses)):
        edges = silhouette_edges(masks[i])
        pts = contours.of(i).astype(np.int64)
        assert 0 < len(pts) <= 64
        assert np.all(edges[pts[:, 1], pts[:, 0]] == 255)
        assert len(np.unique(pts, axis=0)) == len(pts)
        # spread evenly: every edge pixel is near a kept point
        ys, xs = np.nonzero(edges)
        d, _ = cKDTree(pts).query(np.column_stack([xs, ys]))
        assert d.max() <= 6.0 and d.mean() <= 2.0  # 64 of ~100-250 edge pixels: cells of 2-5 px


def test_all_edge_pixels_kept_when_few(model, poses):
    r = ExemplarRenderer(model, replace(ExemplarConfig(), max_contour_points=4096))
    masks, contours = r.masks(poses[:3]), r.contours(poses[:3])
    for i in range(3):
        ys, xs = np.nonzero(silhouette_edges(masks[i]))
        pts = contours.of(i).astype(np.int64)
        assert np.array_equal(np.sort(pts[:, 0] * 1000 + pts[:, 1]), np.sort(xs * 1000 + ys))


def test_distance_transforms_match_scipy(model, renderer, poses):
    masks = renderer.masks(poses)
    dts = renderer.distance_transforms(poses)
    assert dts.dtype == np.float32
    r8 = ExemplarRenderer(model, replace(ExemplarConfig(), dt_dtype="uint8", dt_steps_per_px=4))
    dts8 = r8.distance_transforms(poses)
    assert dts8.dtype == np.uint8
    for i in range(len(poses)):
        ref = edt(silhouette_edges(masks[i]))
        np.testing.assert_allclose(dts[i], ref, atol=1e-4)
        near = ref < 63
        np.testing.assert_allclose(dts8[i][near] / 4.0, ref[near], atol=0.125 + 1e-6)
        assert np.all(dts8[i][~near] >= 250)


def test_empty_silhouette_gives_no_points_and_diagonal_dt(model):
    cfg = replace(ExemplarConfig(), scale_px_per_m=5.0, width_px=16, height_px=16, dt_dtype="float32")
    r = ExemplarRenderer(model, cfg)
    far = random_poses(np.random.default_rng(0), 1)
    ex = r.exemplars(far)
    assert len(ex.contours.of(0)) > 0  # still visible at 5 px/m
    # an exemplar set whose only contour is empty: distances use the image diagonal
    empty = type(ex)(ContourSet(np.zeros(2, np.int64), np.zeros((0, 2), np.int16)), ex.dts, 1.0)
    assert directed_chamfer(empty, ex)[0, 0] == pytest.approx(math.hypot(16, 16))


def test_chamfer_distances_match_numpy(renderer, poses):
    ex = renderer.exemplars(poses)
    D1 = directed_chamfer(ex, ex)
    for a in range(len(poses)):
        for b in range(len(poses)):
            assert D1[a, b] == pytest.approx(directed(ex.contours.of(a), ex.dts[b]), rel=1e-5)
    D = chamfer_matrix(ex)
    np.testing.assert_allclose(D, 0.5 * (D1 + D1.T), rtol=1e-6)
    np.testing.assert_array_equal(np.diag(D), 0.0)
    np.testing.assert_array_equal(D, D.T)
    assert np.all(D[~np.eye(len(poses), dtype=bool)] > 0)
    rng = np.random.default_rng(5)
    ia, ib = rng.integers(0, len(poses), (2, 30))
    np.testing.assert_allclose(chamfer_pairs(ex, ia, ex, ib), D[ia, ib], rtol=1e-6)
    np.testing.assert_allclose(chamfer_matrix(ex, ex, ia[:4], ib[:5]), D[np.ix_(ia[:4], ib[:5])], rtol=1e-6)


def test_uint8_chamfer_close_to_float(model, poses):
    r8 = ExemplarRenderer(model, ExemplarConfig())
    rf = ExemplarRenderer(model, replace(ExemplarConfig(), dt_dtype="float32"))
    np.testing.assert_allclose(chamfer_matrix(r8.exemplars(poses)), chamfer_matrix(rf.exemplars(poses)), atol=0.13)


def test_contour_set_subset_and_concatenate(renderer, poses):
    c = renderer.contours(poses)
    idx = np.array([3, 0, 3, 7])
    s = c.subset(idx)
    for k, i in enumerate(idx):
        np.testing.assert_array_equal(s.of(k), c.of(i))
    both = ContourSet.concatenate([s, c])
    np.testing.assert_array_equal(both.of(4), c.of(0))
    with pytest.raises(ValueError, match="offsets"):
        ContourSet(np.array([0, 5]), np.zeros((3, 2)))


def test_source_and_input_checks(renderer, poses):
    src = PoseArraySource(renderer, poses)
    ex = src.render(np.array([2, 5]))
    np.testing.assert_array_equal(ex.contours.of(1), renderer.contours(poses[5:6]).of(0))
    with pytest.raises(ValueError, match=r"\(N, 13\)"):
        renderer.contours(np.zeros((2, 12)))
    with pytest.raises(ValueError, match="n_poses"):
        PoseArraySource(renderer, lambda ids: poses[ids])
    with pytest.raises(ValueError, match="ia must lie"):
        chamfer_matrix(ex, ex, [5], [0])


def test_edt_kernel_matches_scipy_on_random_images():
    """Binary images of many shapes and densities (a single pixel, lines, none): float output equals
    scipy's exact EDT, uint8 output equals its quantised value exactly."""
    rng = np.random.default_rng(8)
    images = [np.zeros((5, 7), np.uint8), np.eye(9, 13, dtype=np.uint8), np.ones((1, 1), np.uint8)]
    for _ in range(150):
        h, w = rng.integers(1, 48, 2)
        images.append((rng.random((h, w)) < rng.choice([0.002, 0.02, 0.2, 0.7])).astype(np.uint8))
    for e in images:
        h, w = e.shape
        lut = _k.quantised_sqrt_table((h - 1) ** 2 + (w - 1) ** 2 + 1, 4.0)
        g = np.empty((h, w), np.int64)
        f = np.empty((h, w), np.float32)
        q = np.empty((h, w), np.uint8)
        _k.edge_distance_transform(e, g, f, 0.0, 99.0, lut)
        _k.edge_distance_transform(e, g, q, 4.0, 99.0, lut)
        if not e.any():
            assert np.all(f == 99.0) and np.all(q == 255)
            continue
        ref = edt(e)
        np.testing.assert_allclose(f, ref, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(q, np.minimum(255, np.floor(ref * 4.0 + 0.5)).astype(np.uint8))


def test_bounded_chamfer_is_exact_up_to_its_bound(model, poses):
    """symmetric_bounded: the exact bi-directional distance whenever it is <= the bound, else a value > it."""
    ex = ExemplarRenderer(model, ExemplarConfig()).exemplars(poses)
    D = exact_chamfer(ex, ex)
    off, lin, flat = ex.contours.offsets, ex.linear_points(), ex.flat_dts()
    np.testing.assert_allclose(D, chamfer_matrix(ex), rtol=1e-6)  # the reference is the library's distance
    stops = 0
    for a, b in itertools.product(range(len(poses)), repeat=2):
        d = D[a, b]
        for bound in (0.0, 0.3 * d, np.nextafter(d, 0.0), d, d + 1.0, np.inf):
            v = _k.symmetric_bounded(off, lin, flat, ex.dt_scale, a, off, lin, flat, ex.dt_scale, b, 99.0, bound)
            if d <= bound:
                assert v == d
            else:
                assert v > bound
                stops += v != d
    assert stops > 0  # some sums really stopped early
