import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import forward_kinematics, keypoints
from mvpose.estimate import _verification_kernels as vk
from mvpose.estimate.camera_relative import camera_azimuth, camera_relative_pose
from mvpose.estimate.estimate_config import CascadeConfig
from mvpose.estimate.exemplar_verification import (
    OUTSIDE_ROI_PX,
    _unique_rows,
    optical_axis_azimuth,
    torso_correction_angle,
    verify_by_exemplars,
)
from mvpose.estimate.padded_contours import PaddedContours
from mvpose.estimate.pose_selection import PoseCandidates, nms_pose_distance
from mvpose.library.build import open_library
from mvpose.library.exemplar_tree import ExemplarTree
from mvpose.library.library_config import load_library_config
from mvpose.library.pose_grid import PoseGrid
from mvpose.preprocess.foreground_features import CameraFeatures
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.edges import distance_transform, silhouette_edges
from mvpose.render.rasterize import render_silhouette
from mvpose.train.matching_likelihoods import look_at_camera

TINY = Path(__file__).resolve().parents[2] / "configs" / "library" / "tiny.toml"
ROOT = np.array([0.2, -0.1, 1.1])


def test_best_chamfer_kernel_matches_brute_force():
    rng = np.random.default_rng(0)
    dt = rng.uniform(0, 9, size=(30, 40)).astype(np.float32)
    mask = (rng.uniform(size=(30, 40)) < 0.7).astype(np.uint8) * 255
    pts = rng.integers(-6, 7, size=(25, 2)).astype(np.int32)
    offsets = np.array([0, 10, 25], np.int64)
    node = np.array([0, 1, 1])
    ax = rng.uniform(-3, 42, size=(3, 4))
    ay = rng.uniform(-3, 32, size=(3, 4))
    # Samples on the same and on a neighbouring pixel (overlapping windows, skipped once scored).
    ax[:, 1], ay[:, 1] = ax[:, 0], ay[:, 0]
    ax[:, 2], ay[:, 2] = ax[:, 0] + 1.0, ay[:, 0]
    best, bx, by = np.empty(3), np.empty(3, np.int64), np.empty(3, np.int64)
    contours = PaddedContours(pts, offsets)
    padded, stride, lin = contours.padded(dt, OUTSIDE_ROI_PX)
    vk.best_chamfer_locations(
        dt, mask, padded, contours.pad, stride, lin, contours.box, pts, offsets, node, ax, ay, 1, OUTSIDE_ROI_PX,
        np.arange(3), best, bx, by,
    )  # fmt: skip
    for k in range(3):
        p = pts[offsets[node[k]] : offsets[node[k] + 1]]
        want = (np.inf, -1, -1)
        for s in range(4):
            x0, y0 = int(np.floor(ax[k, s] + 0.5)), int(np.floor(ay[k, s] + 0.5))
            if not (0 <= x0 < 40 and 0 <= y0 < 30) or mask[y0, x0] == 0:
                continue
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    u, v = x0 + dx + p[:, 0], y0 + dy + p[:, 1]
                    inside = (u >= 0) & (u < 40) & (v >= 0) & (v < 30)
                    vals = np.where(inside, dt[np.clip(v, 0, 29), np.clip(u, 0, 39)], OUTSIDE_ROI_PX)
                    if vals.mean() < want[0] - 1e-9:
                        want = (vals.mean(), x0 + dx, y0 + dy)
        assert best[k] == pytest.approx(want[0], rel=1e-5)
        if np.isfinite(want[0]):
            assert (bx[k], by[k]) == want[1:]


@pytest.mark.parametrize("grouped", [False, True])
def test_best_chamfer_kernel_equals_the_sequential_search_bit_for_bit(grouped):
    """Eight locations scored side by side, and sums kept for the next candidates of the same exemplar (full
    or partial), give the in-order search's minimum and location exactly, in any candidate order."""
    rng = np.random.default_rng(5)
    dt = np.round(rng.uniform(0, 9, size=(40, 50)), 1).astype(np.float32)  # ties between locations occur
    mask = (rng.uniform(size=(40, 50)) < 0.8).astype(np.uint8) * 255
    counts = rng.integers(0, 30, 8)
    offsets = np.r_[0, np.cumsum(counts)].astype(np.int64)
    pts = rng.integers(-8, 9, size=(offsets[-1], 2)).astype(np.int32)
    k_n, n_s, radius = 60, 5, 2
    node = rng.integers(0, 8, k_n)
    ax = rng.uniform(-4, 54, size=(k_n, n_s))
    ay = rng.uniform(-4, 44, size=(k_n, n_s))
    ax[:, 1], ay[:, 1] = ax[:, 0] + 1.0, ay[:, 0]  # overlapping windows
    # Candidates of one node searching near each other, as the cameras' projected roots do.
    ax[k_n // 2 :] = ax[: k_n // 2] + rng.integers(-2, 3, size=(k_n // 2, 1))
    ay[k_n // 2 :] = ay[: k_n // 2] + rng.integers(-2, 3, size=(k_n // 2, 1))
    node[k_n // 2 :] = node[: k_n // 2]
    order = np.argsort(node, kind="stable") if grouped else rng.permutation(k_n)
    best, bx, by = np.empty(k_n), np.empty(k_n, np.int64), np.empty(k_n, np.int64)
    contours = PaddedContours(pts, offsets)
    padded, stride, lin = contours.padded(dt, OUTSIDE_ROI_PX)
    vk.best_chamfer_locations(
        dt, mask, padded, contours.pad, stride, lin, contours.box, pts, offsets, node, ax, ay, radius,
        OUTSIDE_ROI_PX, order, best, bx, by,
    )  # fmt: skip
    for k in range(k_n):
        p = pts[offsets[node[k]] : offsets[node[k] + 1]].tolist()
        want, seen = (np.inf, -1, -1), set()
        for s_ in range(n_s):
            x0, y0 = int(np.floor(ax[k, s_] + 0.5)), int(np.floor(ay[k, s_] + 0.5))
            if not (0 <= x0 < 50 and 0 <= y0 < 40) or mask[y0, x0] == 0:
                continue
            for dy in range(-radius, radius + 1):
                for dx in range(-radius, radius + 1):
                    x, y = x0 + dx, y0 + dy
                    if 0 <= x < 50 and 0 <= y < 40:
                        if (x, y) in seen:
                            continue
                        seen.add((x, y))
                    acc = 0.0
                    for u, v in p:
                        acc += float(dt[y + v, x + u]) if 0 <= x + u < 50 and 0 <= y + v < 40 else OUTSIDE_ROI_PX
                    m = acc / max(len(p), 1)
                    if m < want[0]:
                        want = (m, x, y)
        assert best[k] == want[0], k
        assert (bx[k], by[k]) == want[1:], k


def test_unique_rows_is_numpys_unique_over_rows():
    rng = np.random.default_rng(3)
    cams, xs, ys = rng.integers(0, 3, 40), rng.integers(0, 9, 40) * 1.5 - 4.25, rng.integers(0, 9, 40) / 3
    distinct = np.column_stack([cams, xs, ys])
    for n in (1, 2, 500):
        key = distinct[rng.integers(0, len(distinct), n)]
        want, want_inverse = np.unique(key, axis=0, return_inverse=True)
        got, got_inverse = _unique_rows(key)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(got_inverse, want_inverse.reshape(-1))
        np.testing.assert_array_equal(got[got_inverse], key)


def test_torso_correction_angle_closed_form_and_sign():
    # Camera at the origin looking along +x; a root 1.5 m to its left (+y) at 5 m.
    cam = look_at_camera("c", [0.0, 0.0, 1.0], [5.0, 0.0, 1.0])
    assert math.cos(optical_axis_azimuth(cam)) == pytest.approx(-1.0)
    root = np.array([[5.0, 1.5, 1.0], [5.0, -1.5, 1.0], [5.0, 0.0, 1.0]])
    corr = torso_correction_angle(cam, root)
    np.testing.assert_allclose(corr, [math.atan(0.3), -math.atan(0.3), 0.0], atol=1e-12)
    assert cam.project(root[:1])[0, 0] < cam.cx  # positive correction = root left of the image centre
    # Optical-axis convention + ψ_corr reproduces the ray-based camera-relative heading.
    pose = np.zeros((3, 13))
    pose[:, 2] = 0.4
    rel = camera_relative_pose(pose, root, cam)[:, 2]
    np.testing.assert_allclose(
        np.cos(rel + optical_axis_azimuth(cam) + corr - 0.4), 1.0, atol=1e-12
    )  # ψt = ψt_rel + a_axis + ψ_corr


def _features(cam, mask, factor, depth):
    edges = silhouette_edges(mask)
    h, w = mask.shape
    return CameraFeatures(
        cam.name, mask, edges, distance_transform(edges), np.zeros((h, w, 3), np.uint8), (0, 0, w, h),
        (0, 0, cam.width, cam.height), cam.fx / depth, factor, cam, depth,
    )  # fmt: skip


@pytest.fixture(scope="module")
def scene(tmp_path_factory, tiny_library_path):
    path = tmp_path_factory.mktemp("lib") / "tiny.h5"
    config = load_library_config(TINY)
    shutil.copy(tiny_library_path, path)
    lib = open_library(path)
    model = load_body_model()
    grid = PoseGrid.from_arrays(
        {k: np.asarray(v) for k, v in lib.arrays("grid").items()}, json.loads(lib.attrs["grid_meta"])
    )
    tree = ExemplarTree.from_arrays({k: np.asarray(v) for k, v in lib.arrays("tree").items()})
    mesh = BodyMesh.from_model(model, 12, 16)
    truth = grid.poses(np.array([1234]))[0]
    scale = config.exemplars.scale_px_per_m
    feats = []
    # Azimuths on the tiny grid's 90° ψt steps, so the truth is a grid pose in every camera.
    for az in (0.0, 0.5 * np.pi, np.pi):
        full = look_at_camera(f"c{az:.2f}", ROOT + np.array([5 * np.cos(az), 5 * np.sin(az), 1.2]), ROOT)
        depth = float(full.depth(ROOT[None])[0])
        factor = scale / (full.fx / depth)
        cam = full.scaled(factor)
        fk = forward_kinematics(model, truth[None], ROOT[None])
        mask = render_silhouette(mesh, fk.part_transforms[0], cam).mask
        feats.append(_features(cam, mask, factor, depth))
    size = (config.exemplars.width_px, config.exemplars.height_px)
    return dict(model=model, grid=grid, tree=tree, truth=truth, feats=feats, size=size)


def _candidates(scene, poses, camera=0, root_px_shift=(0.0, 0.0)):
    grid, tree, f = scene["grid"], scene["tree"], scene["feats"][camera]
    n = len(poses)
    full_cam = f.camera.scaled(1.0 / f.factor)
    rp = full_cam.project(ROOT[None])[0] + np.asarray(root_px_shift)
    ids = grid.nearest(camera_relative_pose(poses, ROOT[None], f.camera))
    return PoseCandidates(
        pose=np.asarray(poses, np.float64),
        pose_id=ids,
        camera=np.full(n, camera, np.int64),
        root_px=np.repeat(rp[None], n, axis=0),
        leaf=np.asarray(tree.leaf_of_pose)[ids].astype(np.int64),
        chamfer=np.zeros(n),
        score=np.zeros(n),
    )


def _hypotheses(scene):
    truth, grid = scene["truth"], scene["grid"]
    rng = np.random.default_rng(5)
    wrong = [truth.copy() for _ in range(3)]
    for p, d in zip(wrong, (np.pi, 0.5 * np.pi, -0.5 * np.pi), strict=True):
        p[2] = (p[2] + d + np.pi) % (2 * np.pi) - np.pi
    others = grid.poses(rng.choice(grid.n_poses, 6, replace=False))
    others[:, 2] = truth[2]
    return np.concatenate([np.array(wrong), others, truth[None]])  # truth last: ranking must find it


def _verify(scene, cands, **kw):
    return verify_by_exemplars(
        cands, scene["feats"], grid=scene["grid"], tree=scene["tree"], model=scene["model"],
        approx_root=ROOT + np.array([0.12, -0.08, 0.05]), config=CascadeConfig(u_pos_ver_ex_cm=1.75, k_pos_ver_ex=50),
        exemplar_size=scene["size"], **kw,
    )  # fmt: skip


@pytest.mark.parametrize("camera", [0, 1])
def test_verification_recovers_root_and_ranks_truth_first(scene, camera):
    model, truth = scene["model"], scene["truth"]
    hyp = _hypotheses(scene)
    res = _verify(scene, _candidates(scene, hyp, camera=camera))
    assert len(res) >= 1 and np.all(np.diff(res.score) <= 0)
    assert np.all(res.consistent)
    kp_true = keypoints(model, truth[None], ROOT[None])[0]
    kp = keypoints(model, res.pose, res.root)
    d_cm = np.linalg.norm(kp - kp_true, axis=2).mean(axis=1) * 100
    assert d_cm[0] < 5.0, f"best-ranked pose is {d_cm[0]:.1f} cm (eq. 7) from the truth; all: {np.round(d_cm, 1)}"
    assert np.linalg.norm(res.root[0] - ROOT) < 0.04
    # The 180° flip scores clearly lower than the truth.
    flip = np.flatnonzero(res.candidate == 0)
    assert flip.size == 0 or res.score[flip[0]] < res.score[0] - 1.0
    # ψ_corr is the change of the proposing camera's ray azimuth between approx root and x.
    cam = scene["feats"][camera].camera
    a = camera_azimuth(cam, res.root[:1])[0] - camera_azimuth(cam, (ROOT + np.array([0.12, -0.08, 0.05]))[None])[0]
    assert np.cos(res.psi_corr[0] - a) == pytest.approx(1.0)
    # Best root pixels reproject to the true root in every camera (full resolution).
    for c, f in enumerate(scene["feats"]):
        full = f.camera.scaled(1.0 / f.factor)
        assert np.linalg.norm(res.root_px[0, c] - full.project(ROOT[None])[0]) < 2.5 / f.factor


def test_inconsistent_triangulations_are_dropped(scene):
    cands = _candidates(scene, scene["truth"][None])
    strict = _verify(scene, cands, max_reprojection_px=1e-6)
    assert len(strict) == 0
    kept = _verify(scene, cands, max_reprojection_px=1e-6, keep_inconsistent=True)
    assert len(kept) == 1 and not kept.consistent[0] and np.isnan(kept.root).all()
    assert len(_verify(scene, cands)) == 1


def test_no_foreground_support_gives_no_pose(scene):
    # Root pixel moved far off the person: no sampled root projects onto foreground in any camera.
    cands = _candidates(scene, scene["truth"][None], root_px_shift=(200.0, 0.0))
    res = _verify(scene, cands, keep_inconsistent=True)
    assert len(res) == 1 and not res.consistent[0]
    assert np.all(res.per_camera_chamfer == 20.0)


def test_input_errors(scene):
    cands = _candidates(scene, scene["truth"][None])
    with pytest.raises(ValueError, match="approx_root"):
        verify_by_exemplars(
            cands, scene["feats"], grid=scene["grid"], tree=scene["tree"], model=scene["model"],
            approx_root=[1.0, 2.0], config=CascadeConfig(), exemplar_size=scene["size"],
        )  # fmt: skip
    kw = dict(grid=scene["grid"], tree=scene["tree"], model=scene["model"], approx_root=ROOT)
    kw.update(config=CascadeConfig(), exemplar_size=scene["size"])
    with pytest.raises(ValueError, match="features"):
        verify_by_exemplars(cands, [], **kw)
    with pytest.raises(ValueError, match="camera indices"):
        verify_by_exemplars(_candidates(scene, scene["truth"][None], camera=1), scene["feats"][:1], **kw)


@pytest.mark.parametrize("keep_inconsistent", [False, True])
def test_triangulating_a_growing_prefix_equals_triangulating_everything(scene, monkeypatch, keep_inconsistent):
    """Steps 5–7 run on a prefix of the ranking that doubles; the result must be that of the whole list."""
    from mvpose.estimate import exemplar_verification as ev

    model, grid, truth = scene["model"], scene["grid"], scene["truth"]
    rng = np.random.default_rng(11)
    near = np.repeat(truth[None], 40, axis=0)
    near[:, 3:] += rng.normal(0.0, 0.04, (40, 10))  # arm variants: some closer than u_PosVerEx to another
    poses = np.concatenate([near, grid.poses(rng.choice(grid.n_poses, 60, replace=False))])
    parts = [
        _candidates(scene, poses[i::3], camera=i, root_px_shift=(0.0, 6.0 * i)) for i in range(3)
    ]  # a shifted root pixel leaves some triangulations inconsistent
    cands = PoseCandidates(
        *(np.concatenate([getattr(p, f) for p in parts]) for f in PoseCandidates.__dataclass_fields__)
    )
    approx = ROOT + np.array([0.12, -0.08, 0.05])
    kw = dict(grid=grid, tree=scene["tree"], model=model, approx_root=approx, exemplar_size=scene["size"])
    kw.update(keep_inconsistent=keep_inconsistent, max_reprojection_px=1.5)
    everything = verify_by_exemplars(
        cands, scene["feats"], config=CascadeConfig(k_pos_ver_ex=10**6, u_pos_ver_ex_cm=0.0), **kw
    )
    assert 0 < everything.consistent.sum() < len(cands)  # the case covers both kinds
    ranked = everything if keep_inconsistent else everything.take(np.flatnonzero(everything.consistent))
    r = np.where(np.isfinite(ranked.root), ranked.root, approx[None])
    for k_keep in (3, 7, 25, 10**4):
        monkeypatch.setattr(ev, "_FIRST_PREFIX", 1)  # 2 K_PosVerEx first, then doublings
        got = verify_by_exemplars(
            cands, scene["feats"], config=CascadeConfig(k_pos_ver_ex=k_keep, u_pos_ver_ex_cm=1.75), **kw
        )
        want = ranked.take(nms_pose_distance(keypoints(model, ranked.pose, r), 1.75, k_keep))
        assert len(got) == len(want) and len(got) <= k_keep
        for field in got.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field), err_msg=field)
