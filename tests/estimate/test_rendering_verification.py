"""Rendering-based verification (§3.6.2, eq. 9): chamfer kernel vs brute force, eq. 9 product, ranking of the truth."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import forward_kinematics
from mvpose.estimate import _rendering_kernels as rk
from mvpose.estimate.rendering_verification import (
    DEFAULT_SIGMA_PX,
    EMPTY_RENDER_PENALTY_PX,
    EdgeFeatures,
    edge_features_from_mask,
    verify_by_rendering,
)
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.edges import distance_transform, silhouette_edges
from mvpose.render.rasterize import render_silhouette
from mvpose.train.matching_likelihoods import look_at_camera

ROOT = np.array([0.2, -0.1, 1.25])
TRUTH = np.radians([90, 90, 20, 0, 0, 30, 40, 0, 60, 20, 30, 10, 45])


@pytest.fixture(scope="module")
def model():
    return load_body_model()


@pytest.fixture(scope="module")
def mesh(model):
    return BodyMesh.from_model(model, 12, 16)


def _cameras(scale: float = 1.0):
    az = np.radians([0.0, 120.0, 240.0])
    cams = [look_at_camera(f"c{k}", ROOT + 4.0 * np.array([np.cos(a), np.sin(a), 0.3]), ROOT) for k, a in enumerate(az)]
    return [c.scaled(scale) for c in cams] if scale != 1.0 else cams


def _roi_features(camera, mask, pad: int) -> EdgeFeatures:
    """Features cropped to the silhouette's box + pad (as CameraFeatures keep only their ROI)."""
    rows, cols = np.nonzero(mask)
    x0, y0 = max(0, cols.min() - pad), max(0, rows.min() - pad)
    x1, y1 = min(camera.width, cols.max() + 1 + pad), min(camera.height, rows.max() + 1 + pad)
    crop = mask[y0:y1, x0:x1]
    edges = silhouette_edges(crop)
    return EdgeFeatures(camera, edges, distance_transform(edges), (int(x0), int(y0), int(x1), int(y1)))


@pytest.fixture(scope="module")
def scene(model):
    """Three library-scale cameras (~60 px/m at the subject) and ROI features of the truth, drawn with a finer mesh."""
    cams = _cameras(0.3)
    fine = BodyMesh.from_model(model, 24, 32)
    T = forward_kinematics(model, TRUTH[None], ROOT[None]).part_transforms[0]
    feats = [_roi_features(c, render_silhouette(fine, T, c).mask, 8) for c in cams]
    return cams, feats


def _blob_mask(rng, h, w):
    yy, xx = np.mgrid[:h, :w]
    m = np.zeros((h, w), bool)
    for _ in range(4):
        cy, cx = rng.uniform(0, h), rng.uniform(0, w)
        ry, rx = rng.uniform(3, h / 3), rng.uniform(3, w / 3)
        m |= ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 < 1
    return m.astype(np.uint8) * 255


def _naive_chamfer(mask, ox, oy, cuts, dt, roi0, image_edges, margin, cap=np.inf):
    """Brute force: edges by erosion, DT look-up with clamp + distance, nearest rendered edge by cdist."""
    pad = np.pad(mask != 0, 1, constant_values=False)
    # borders that are no cut count as inside
    if not cuts[0]:
        pad[:, 0] = pad[:, 1]
    if not cuts[1]:
        pad[0, :] = pad[1, :]
    if not cuts[2]:
        pad[:, -1] = pad[:, -2]
    if not cuts[3]:
        pad[-1, :] = pad[-2, :]
    inner = pad[1:-1, 1:-1]
    nb_out = ~pad[:-2, 1:-1] | ~pad[2:, 1:-1] | ~pad[1:-1, :-2] | ~pad[1:-1, 2:]
    er, ec = np.nonzero(inner & nb_out)
    if len(er) == 0:
        return 0.0, 0, 0.0, 0
    cam_x, cam_y = ec + ox, er + oy
    u, v = cam_x - roi0[0], cam_y - roi0[1]
    cu, cv = np.clip(u, 0, dt.shape[1] - 1), np.clip(v, 0, dt.shape[0] - 1)
    d_ri = np.minimum(dt[cv, cu] + np.hypot(u - cu, v - cv), cap).mean()
    rows, cols = np.nonzero(mask)
    bx0, by0, bx1, by1 = cols.min(), rows.min(), cols.max() + 1, rows.max() + 1
    q = image_edges - [ox, oy]
    sel = (q[:, 0] >= bx0 - margin) & (q[:, 0] < bx1 + margin) & (q[:, 1] >= by0 - margin) & (q[:, 1] < by1 + margin)
    if not sel.any():
        return d_ri, len(er), 0.0, 0
    d_ir = np.minimum(cdist(q[sel], np.stack([ec, er], axis=1)).min(axis=1), cap).mean()
    return d_ri, len(er), d_ir, int(sel.sum())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_chamfer_kernel_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    h, w = 50, 70
    mask = _blob_mask(rng, h, w)
    rows, cols = np.nonzero(mask)
    bbox = (int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1)
    ox, oy = int(rng.integers(0, 20)), int(rng.integers(0, 20))
    roi0 = (ox + int(rng.integers(0, 15)), oy + int(rng.integers(0, 15)))
    dt = rng.uniform(0, 30, size=(30, 40)).astype(np.float32)
    image_edges = np.stack([rng.integers(0, 110, 300), rng.integers(0, 90, 300)], axis=1).astype(np.int32)
    buf = np.empty((h * w, 2), np.int32)
    from mvpose.estimate.rendering_verification import ALL_EDGES_MARGIN

    for margin in (5, ALL_EDGES_MARGIN):
        for cuts in ((False,) * 4, (True,) * 4, (True, False, False, True)):
            got = rk.rendered_chamfer(mask, *bbox, ox, oy, *cuts, dt, *roi0, image_edges, margin, buf)
            want = _naive_chamfer(mask, ox, oy, cuts, dt, roi0, image_edges, margin)
            assert got[1] == want[1] and got[3] == want[3]
            np.testing.assert_allclose([got[0], got[2]], [want[0], want[2]], rtol=1e-9, atol=1e-9)
        if margin != 5:
            assert got[3] == len(image_edges)  # every image edge pixel counts
    # The robust chamfer: every pixel's distance capped, in both directions.
    for cap in (0.5, 3.0, 8.0):
        got = rk.rendered_chamfer(mask, *bbox, ox, oy, *(False,) * 4, dt, *roi0, image_edges, 5, buf, cap)
        want = _naive_chamfer(mask, ox, oy, (False,) * 4, dt, roi0, image_edges, 5, cap)
        assert got[1] == want[1] and got[3] == want[3]
        np.testing.assert_allclose([got[0], got[2]], [want[0], want[2]], rtol=1e-9, atol=1e-9)
        assert got[0] <= cap and got[2] <= cap


def test_rendered_edges_equal_silhouette_edges():
    mask = _blob_mask(np.random.default_rng(5), 40, 60)
    rows, cols = np.nonzero(mask)
    bbox = (int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1)
    buf = np.empty((40 * 60, 2), np.int32)
    for border_is_edge in (False, True):
        n = rk.rendered_edge_points(mask, *bbox, *(border_is_edge,) * 4, buf)
        er, ec = np.nonzero(silhouette_edges(mask, border_is_edge=border_is_edge))
        np.testing.assert_array_equal(buf[:n], np.stack([ec, er], axis=1))  # row-major order


def test_nearest_point_distance_is_exact():
    rng = np.random.default_rng(3)
    pts = np.stack([rng.integers(0, 50, 80), rng.integers(10, 40, 80)], axis=1).astype(np.int32)
    pts = pts[np.lexsort((pts[:, 0], pts[:, 1]))]
    starts = np.empty(31, np.int64)
    rk.row_starts(pts, len(pts), 10, 30, starts)
    for q in rng.integers(-10, 60, size=(100, 2)):
        got = rk.nearest_point_distance(pts, starts, 10, 30, int(q[0]), int(q[1]))
        assert got == pytest.approx(np.hypot(*(pts - q).T).min(), abs=1e-12)
        capped = rk.nearest_point_distance(pts, starts, 10, 30, int(q[0]), int(q[1]), 4.0)
        assert capped == pytest.approx(min(np.hypot(*(pts - q).T).min(), 4.0), abs=1e-12)


def _candidates(rng, n_angle: int = 24):
    """Truth first, then single-angle ±10° and single-axis ±5 cm perturbations."""
    poses, roots = [TRUTH], [ROOT]
    for j in rng.choice(13, size=n_angle):
        p = TRUTH.copy()
        p[j] += np.radians(10.0) * rng.choice([-1.0, 1.0])
        poses.append(p)
        roots.append(ROOT)
    for a in range(3):
        for s in (-1.0, 1.0):
            r = ROOT.copy()
            r[a] += 0.05 * s
            poses.append(TRUTH)
            roots.append(r)
    return np.array(poses), np.array(roots)


def test_truth_ranks_first_among_perturbed_candidates(model, mesh, scene):
    cams, feats = scene
    poses, roots = _candidates(np.random.default_rng(7))
    res = verify_by_rendering(model, poses, roots, cams, feats, k_keep=10, mesh=mesh)
    assert res.order[0] == 0
    assert len(res) == 10
    np.testing.assert_array_equal(res.pose[0], TRUTH)
    np.testing.assert_array_equal(res.root[0], ROOT)
    total = res.chamfer.sum(axis=1)
    second = np.sort(total)[1]
    print(f"\ntruth sum O_c {total[0]:.3f} px, best perturbed {second:.3f} px, median {np.median(total[1:]):.3f}")
    assert total[0] < second
    assert (res.n_rendered_edges > 0).all()


def test_default_mesh_scores_like_a_fine_one(model, scene):
    """The default tessellation (DEFAULT_MESH_RESOLUTION, the config's default) against a 32 x 48 mesh of the
    same superquadrics at the library scale: eq. 9's O_c within a small fraction of a pixel, the same ranking."""
    from mvpose.estimate.estimate_config import CascadeConfig
    from mvpose.estimate.rendering_verification import DEFAULT_MESH_RESOLUTION

    assert CascadeConfig().rdr_mesh_resolution == DEFAULT_MESH_RESOLUTION
    cams, feats = scene
    poses, roots = _candidates(np.random.default_rng(8))
    default = verify_by_rendering(model, poses, roots, cams, feats, k_keep=len(poses))
    fine = verify_by_rendering(
        model, poses, roots, cams, feats, k_keep=len(poses), mesh=BodyMesh.from_model(model, 32, 48)
    )
    diff = np.abs(default.chamfer - fine.chamfer)
    print(f"\n|O_c(default) - O_c(32 x 48)|: mean {diff.mean():.3f} px, max {diff.max():.3f} px")
    assert diff.mean() < 0.12 and diff.max() < 0.25  # 12 x 16: 0.04 / 0.09 px, 8 x 12: 0.08 / 0.16, 6 x 10: 0.17 / 0.32
    assert default.order[0] == fine.order[0] == 0
    assert np.corrcoef(default.shape_log_likelihood, fine.shape_log_likelihood)[0, 1] > 0.995


def test_eq9_product_is_sum_of_camera_logs(model, mesh, scene):
    cams, feats = scene
    poses, roots = _candidates(np.random.default_rng(8), 6)
    res = verify_by_rendering(model, poses, roots, cams, feats, k_keep=100, mesh=mesh)
    np.testing.assert_allclose(res.camera_log_likelihood, -res.chamfer / DEFAULT_SIGMA_PX)
    np.testing.assert_allclose(res.shape_log_likelihood, res.camera_log_likelihood.sum(axis=1))
    # product of per-camera likelihoods == exp of the summed logs
    np.testing.assert_allclose(
        np.prod(np.exp(res.camera_log_likelihood), axis=1), np.exp(res.shape_log_likelihood), rtol=1e-12
    )
    np.testing.assert_array_equal(res.texture_log_likelihood, 0.0)
    np.testing.assert_array_equal(res.score, res.shape_log_likelihood[res.order])
    assert np.all(np.diff(res.score) <= 0)
    # a fitted PDF: the callable sees the (N, C) chamfer values
    res2 = verify_by_rendering(model, poses, roots, cams, feats, k_keep=100, mesh=mesh, log_pdf=lambda o: -(o**2))
    np.testing.assert_allclose(res2.shape_log_likelihood, -(res.chamfer**2).sum(axis=1))
    # a camera without features adds nothing and has no chamfer
    res3 = verify_by_rendering(model, poses, roots, cams, [feats[0], None, feats[2]], k_keep=100, mesh=mesh)
    assert np.isnan(res3.chamfer[:, 1]).all()
    np.testing.assert_allclose(res3.shape_log_likelihood, res.camera_log_likelihood[:, [0, 2]].sum(axis=1))


def test_texture_hook_and_threads(model, mesh, scene):
    cams, feats = scene
    poses, roots = _candidates(np.random.default_rng(9), 6)
    bonus = np.zeros(len(poses))
    bonus[3] = 1e3
    res = verify_by_rendering(model, poses, roots, cams, feats, k_keep=5, mesh=mesh, texture=lambda p, r: bonus)
    assert res.order[0] == 3
    np.testing.assert_array_equal(res.texture_log_likelihood, bonus)
    threaded = verify_by_rendering(model, poses, roots, cams, feats, k_keep=5, mesh=mesh, n_threads=3)
    serial = verify_by_rendering(model, poses, roots, cams, feats, k_keep=5, mesh=mesh)
    np.testing.assert_array_equal(threaded.chamfer, serial.chamfer)
    with pytest.raises(ValueError, match="texture"):
        verify_by_rendering(model, poses, roots, cams, feats, k_keep=5, mesh=mesh, texture=lambda p, r: bonus[:2])


def test_chunked_render_kernel_equals_per_pose_renders(model, mesh, scene):
    """The one-kernel (camera, chunk) path equals render_silhouette + the brute-force chamfer of every pose."""
    from mvpose.estimate.rendering_verification import _camera_setup

    cams, feats = scene
    rng = np.random.default_rng(12)
    poses, roots = _candidates(rng, 20)
    # Wide and narrow silhouettes in turn, some crossing the region's cuts: a render must not see the last one's
    # pixels beside its box.
    poses = np.concatenate([poses, TRUTH + np.radians(40.0) * rng.normal(size=(40, 13))])
    roots = np.concatenate([roots, ROOT + rng.normal(scale=0.25, size=(40, 3))])
    res = verify_by_rendering(model, poses, roots, cams, feats, k_keep=5, mesh=mesh, n_threads=2)
    T = forward_kinematics(model, poses, roots).part_transforms
    for c, (cam, f) in enumerate(zip(cams, feats, strict=True)):
        s = _camera_setup(c, cam, f, 12)
        for i in range(len(poses)):
            mask = render_silhouette(mesh, T[i], s.region_camera).mask
            d_ri, n_r, d_ir, n_i = _naive_chamfer(mask, *s.origin, s.cuts, s.dt, s.roi_origin, s.image_edges, 1 << 30)
            want = EMPTY_RENDER_PENALTY_PX if n_r == 0 else (d_ri if n_i == 0 else 0.5 * (d_ri + d_ir))
            assert res.n_rendered_edges[i, c] == n_r
            assert res.chamfer[i, c] == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_mesh_of_another_model_is_refused(model, scene):
    cams, feats = scene
    with pytest.raises(TypeError, match="BodyMesh"):
        verify_by_rendering(model, TRUTH, ROOT, cams, feats, k_keep=1, mesh="mesh")
    small = BodyMesh.from_params(model.sq_params[:5], 6, 8)
    with pytest.raises(ValueError, match="same model"):
        verify_by_rendering(model, TRUTH, ROOT, cams, feats, k_keep=1, mesh=small)


def test_out_of_view_candidate_gets_penalty(model, mesh, scene):
    cams, feats = scene
    far = ROOT + np.array([0.0, 0.0, 50.0])  # far above every camera's view
    res = verify_by_rendering(model, TRUTH[None], far[None], cams, feats, k_keep=1, mesh=mesh)
    np.testing.assert_array_equal(res.chamfer, EMPTY_RENDER_PENALTY_PX)


def test_input_errors(model, mesh, scene):
    cams, feats = scene
    with pytest.raises(ValueError, match="features' own camera"):
        verify_by_rendering(model, TRUTH, ROOT, _cameras(), feats, k_keep=1, mesh=mesh)
    with pytest.raises(ValueError, match="k_keep"):
        verify_by_rendering(model, TRUTH, ROOT, cams, feats, k_keep=0, mesh=mesh)
    with pytest.raises(ValueError, match="one per camera"):
        verify_by_rendering(model, TRUTH, ROOT, cams[:2], feats, k_keep=1, mesh=mesh)
    with pytest.raises(ValueError, match="roots"):
        verify_by_rendering(model, TRUTH, ROOT[:2], cams, feats, k_keep=1, mesh=mesh)
    # cameras=None takes the features' cameras
    res = verify_by_rendering(model, TRUTH, ROOT, None, feats, k_keep=1, mesh=mesh)
    assert res.chamfer.shape == (1, 3)


def test_timing_2000_candidates_3_cameras_640x480(model, mesh):
    """Printed, not asserted: N = 2000 candidates x 3 full-resolution 640x480 cameras (~200 px/m)."""
    cams = _cameras()
    T = forward_kinematics(model, TRUTH[None], ROOT[None]).part_transforms[0]
    feats = [edge_features_from_mask(c, render_silhouette(mesh, T, c).mask) for c in cams]
    rng = np.random.default_rng(11)
    poses = TRUTH + np.radians(10.0) * rng.normal(size=(2000, 13)) * (rng.random((2000, 13)) < 0.3)
    roots = ROOT + rng.normal(scale=0.03, size=(2000, 3))
    verify_by_rendering(model, poses[:4], roots[:4], cams, feats, k_keep=1, mesh=mesh)  # compile
    t = time.perf_counter()
    res = verify_by_rendering(model, poses, roots, cams, feats, k_keep=800, mesh=mesh)
    print(f"\nverify_by_rendering N=2000 x 3 cameras 640x480: {time.perf_counter() - t:.3f} s ({res.timings})")
    assert len(res) == 800


def test_robust_chamfer_keeps_an_arm_off_foreground_the_model_cannot_explain(model, mesh):
    """A raised leg in the features (foreground no upper-body part explains) pulls an arm onto it under the
    plain chamfer; with each pixel's distance capped (``truncate_px``), the truth ranks first again."""
    import cv2

    cams = _cameras(0.3)
    fine = BodyMesh.from_model(model, 24, 32)
    T = forward_kinematics(model, TRUTH[None], ROOT[None]).part_transforms[0]
    hip = ROOT + np.array([0.0, -0.05, -0.3])  # a leg raised sideways to hip height
    foot = ROOT + np.array([0.15, -0.9, -0.25])
    feats = []
    for c in cams:
        mask = render_silhouette(fine, T, c).mask.copy()
        (u0, v0), (u1, v1) = c.project(np.stack([hip, foot]))
        cv2.line(mask, (round(u0), round(v0)), (round(u1), round(v1)), 255, 7)
        feats.append(_roi_features(c, mask, 8))
    poses = [TRUTH]
    for phi in (-30.0, 0.0, 30.0, 60.0, 90.0):  # the right arm swept over the leg's side
        for theta in (15.0, 45.0, 75.0, 105.0):
            p = TRUTH.copy()
            p[9], p[10], p[12] = np.radians(phi), np.radians(theta), 0.0
            poses.append(p)
    poses = np.array(poses)
    roots = np.repeat(ROOT[None], len(poses), axis=0)
    plain = verify_by_rendering(model, poses, roots, cams, feats, k_keep=len(poses), mesh=mesh)
    robust = verify_by_rendering(model, poses, roots, cams, feats, k_keep=len(poses), mesh=mesh, truncate_px=5.0)
    assert plain.order[0] != 0  # the leg wins an arm
    assert robust.order[0] == 0
    with pytest.raises(ValueError, match="truncate_px"):
        verify_by_rendering(model, poses, roots, cams, feats, k_keep=1, mesh=mesh, truncate_px=0.0)


def test_robust_chamfer_still_ranks_the_truth_first(model, mesh, scene):
    cams, feats = scene
    poses, roots = _candidates(np.random.default_rng(7))
    res = verify_by_rendering(model, poses, roots, cams, feats, k_keep=10, mesh=mesh, truncate_px=5.0)
    assert res.order[0] == 0
    assert np.nanmax(res.chamfer) <= 5.0
