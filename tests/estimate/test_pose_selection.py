import shutil
from pathlib import Path

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.body.kinematics import keypoints
from mvpose.estimate import _selection_kernels as sk
from mvpose.estimate.camera_relative import camera_relative_pose
from mvpose.estimate.estimate_config import MatchingConfig
from mvpose.estimate.hierarchical_matching import matcher_from_library
from mvpose.estimate.pose_selection import (
    LeafDistanceTransforms,
    edge_rows,
    first_level_ancestor,
    nms_pose_distance,
    select_poses,
)
from mvpose.library.build import open_library
from mvpose.library.exemplar_tree import ExemplarTree
from mvpose.library.exemplars import ExemplarRenderer
from mvpose.library.leaf_distance_transforms import stored_leaf_distance_transforms
from mvpose.library.library_config import load_library_config
from mvpose.library.pose_grid import PoseGrid
from mvpose.render.body_mesh import BodyMesh
from mvpose.render.edges import silhouette_edges
from mvpose.train.matching_likelihoods import library_scale_view, look_at_camera

TINY = Path(__file__).resolve().parents[2] / "configs" / "library" / "tiny.toml"


def _greedy_nms(kp, thr, max_keep):
    kept = []
    for i in range(len(kp)):
        if len(kept) >= max_keep:
            break
        if all(np.linalg.norm(kp[i] - kp[j], axis=1).mean() >= thr for j in kept):
            kept.append(i)
    return np.array(kept)


def test_eq7_nms_equals_brute_force_greedy():
    rng = np.random.default_rng(0)
    base = rng.normal(scale=0.2, size=(40, 8, 3))
    kp = np.concatenate([base, base + rng.normal(scale=0.004, size=base.shape), base + 0.03])
    kp = kp[rng.permutation(len(kp))]
    for thr_cm, k in ((1.25, 1000), (5.0, 1000), (1.25, 17), (0.0, 50)):
        np.testing.assert_array_equal(nms_pose_distance(kp, thr_cm, k), _greedy_nms(kp, thr_cm / 100, k))
    # Poses kilometres apart: the bins widen beyond the threshold to keep the grid small.
    far = np.concatenate([kp, kp[:30] + np.array([4000.0, -3000.0, 2000.0])])
    np.testing.assert_array_equal(nms_pose_distance(far, 1.25, 1000), _greedy_nms(far, 0.0125, 1000))
    # Another number of keypoints: binned by the mean keypoint.
    np.testing.assert_array_equal(nms_pose_distance(kp[:, :5], 1.25, 1000), _greedy_nms(kp[:, :5], 0.0125, 1000))


def test_eq7_nms_equals_brute_force_on_body_poses():
    """Root-aligned keypoints of the body, as pose selection suppresses them: the grid on the arms' difference
    and the mean-keypoint test in front of eq. 7 keep what comparing every pair keeps."""
    from mvpose.body.body_model import load_body_model
    from mvpose.body.kinematics import keypoints

    rng = np.random.default_rng(2)
    base = np.radians(rng.uniform(-40.0, 130.0, size=(150, 13)))
    poses = np.concatenate([base, base + np.radians(rng.normal(scale=0.6, size=base.shape)), base[:60]])
    poses = poses[rng.permutation(len(poses))]
    kp = keypoints(load_body_model(), poses, np.zeros((len(poses), 3)))
    for thr_cm, k in ((1.25, 10_000), (4.0, 10_000), (1.25, 120)):
        want = _greedy_nms(kp, thr_cm / 100, k)
        assert 0 < want.size < len(kp)
        np.testing.assert_array_equal(nms_pose_distance(kp, thr_cm, k), want)


def _scan_chamfer(image, d, scale, slot, xs, ys, ax, ay, penalty):
    """The plain form: every edge point of the image, row-major, tested against each window."""
    ey, ex = np.nonzero(image)
    h, w = d.shape[1:]
    out = np.empty(xs.size)
    for k in range(xs.size):
        acc, n = 0.0, 0
        for x, y in zip(ex, ey, strict=True):
            u, v = x - (xs[k] - ax), y - (ys[k] - ay)
            if 0 <= u < w and 0 <= v < h:
                acc += float(d[slot[k]][v, u]) * scale
                n += 1
        out[k] = acc / n if n else penalty
    return out


def test_first_unseen_is_unique_first_occurrences_minus_earlier_keys():
    rng = np.random.default_rng(5)
    seen = np.zeros(50, dtype=np.bool_)
    earlier = np.zeros(0, np.int64)
    for n in (0, 1, 30, 300):  # successive batches, as the lazy expansion of select_poses calls it
        keys = rng.integers(0, 50, n).astype(np.int64)
        _, first = np.unique(keys, return_index=True)
        first.sort()
        want = first[~np.isin(keys[first], earlier)]
        out = np.empty(n, np.int64)
        got = out[: sk.first_unseen(keys, seen, out)]
        np.testing.assert_array_equal(got, want)
        earlier = np.concatenate([earlier, keys])
        np.testing.assert_array_equal(np.flatnonzero(seen), np.unique(earlier))


def test_image_to_exemplar_chamfer_matches_a_scan_over_all_edges():
    """The kernel equals the plain scan bit for bit, in any visiting order: windows past every image
    border, empty windows, and windows holding every edge point (its linear-offset path)."""
    rng = np.random.default_rng(1)
    dts = rng.integers(0, 255, size=(3, 20, 24)).astype(np.uint8)
    scattered = np.zeros((60, 70), np.uint8)
    scattered[rng.integers(0, 60, 400), rng.integers(0, 70, 400)] = 1
    scattered[:, 69] = 1  # a full last column and row: windows cut by the border
    scattered[59, :] = 1
    compact = np.zeros((60, 70), np.uint8)  # a 10 x 10 patch: many 24 x 20 windows hold all of it
    compact[20:30, 30:40] = rng.random((10, 10)) < 0.3
    # ... and 45 windows of one leaf that all hold the patch (runs of eight and a tail).
    xs = np.concatenate(
        [rng.integers(-30, 100, 300), [10, 200, 80], rng.integers(25, 45, 60), rng.integers(28, 41, 45)]
    )
    ys = np.concatenate([rng.integers(-30, 90, 300), [15, 200, 70], rng.integers(25, 40, 60), rng.integers(20, 29, 45)])
    slot = np.r_[rng.integers(0, 3, xs.size - 45), np.ones(45, np.int64)]
    out = np.empty(xs.size)
    for image in (scattered, compact):
        edge_x, row_start = edge_rows(image)
        for scale, d in ((0.25, dts), (0.3, dts.astype(np.float32) / 7)):
            # Any order, and the callers' order (grouped by leaf: runs of eight take the side-by-side sums).
            for order in (rng.permutation(xs.size), np.argsort(slot, kind="stable")):
                sk.image_to_exemplar_chamfer(edge_x, row_start, d, scale, slot, xs, ys, 11, 9, 20.0, order, out)
                np.testing.assert_array_equal(out, _scan_chamfer(image, d, scale, slot, xs, ys, 11, 9, 20.0))
                assert np.sum(out == 20.0) >= 1  # some window is empty


class _Features:
    """The parts of CameraFeatures that pose selection reads."""

    def __init__(self, edges, camera, offset, factor):
        self.edges, self.camera, self._offset, self._factor = edges, camera, offset, factor

    def to_full(self, px):
        return (np.asarray(px) + self._offset + 0.5) / self._factor - 0.5


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, tiny_library_path):
    path = tmp_path_factory.mktemp("lib") / "tiny.h5"
    config = load_library_config(TINY)
    shutil.copy(tiny_library_path, path)
    lib = open_library(path)
    model = load_body_model()
    grid = PoseGrid.from_arrays(
        {k: np.asarray(v) for k, v in lib.arrays("grid").items()}, __import__("json").loads(lib.attrs["grid_meta"])
    )
    tree = ExemplarTree.from_arrays({k: np.asarray(v) for k, v in lib.arrays("tree").items()})
    return config, lib, model, grid, tree


def test_true_pose_is_among_the_selected_candidates(tiny):
    config, lib, model, grid, tree = tiny
    matcher = matcher_from_library(lib, MatchingConfig())
    renderer = ExemplarRenderer(model, config.exemplars)
    leaf_dts = LeafDistanceTransforms(renderer, grid, tree)
    mesh = BodyMesh.from_model(model, 12, 16)
    root = np.array([0.2, -0.1, 1.1])
    rng = np.random.default_rng(3)
    truth_world = grid.poses(np.array([1234]))[0]
    cams, feats, matches = [], [], []
    # Camera azimuths on the tiny grid's 90° ψt steps, so the camera-relative truth is a grid pose.
    for az in (0.0, 0.5 * np.pi, np.pi):
        cam = look_at_camera(f"c{az}", root + np.array([5 * np.cos(az), 5 * np.sin(az), 1.2]), root)
        rel = camera_relative_pose(truth_world[None], root[None], cam)[0]
        assert np.isfinite(rel).all()
        dt, root_xy, mask = library_scale_view(
            mesh, model, truth_world, root, cam, config.exemplars.scale_px_per_m, 60, clutter=5, rng=rng
        )
        m = matcher.match(dt, (0, 0, dt.shape[1], dt.shape[0]))
        factor = config.exemplars.scale_px_per_m / (cam.K[0, 0] / cam.depth(root[None])[0])
        offset = (cam.project(root[None])[0] + 0.5) * factor - 0.5 - root_xy
        cams.append(cam)
        feats.append(_Features(silhouette_edges(mask), cam, offset, factor))
        matches.append(m)
    selection = dict(
        tree=tree,
        grid=grid,
        model=model,
        leaf_dts=leaf_dts,
        exemplar_size=(config.exemplars.width_px, config.exemplars.height_px),
        approx_root=root,
        k_pos_sel=300,
        u_pos_sel_cm=1.25,
    )
    cands = select_poses(matches, feats, **selection)
    assert 0 < len(cands) <= 300
    assert np.all(np.diff(cands.score) <= 1e-12)  # ranked
    kp_true = keypoints(model, truth_world, np.zeros(3))[0]
    d = np.linalg.norm(keypoints(model, cands.pose, np.zeros((len(cands), 3))) - kp_true, axis=2).mean(axis=1) * 100
    assert d.min() < 3.0, f"best candidate is {d.min():.1f} cm from the truth"
    # The candidates' root pixels point back at the true root in their camera.
    for c, cam in enumerate(cams):
        sel = cands.camera == c
        if sel.any():
            err = np.linalg.norm(cands.root_px[sel][:5] - cam.project(root[None])[0], axis=1)
            assert np.median(err) < 15.0
    # The library's stored leaf DTs (memory-mapped, nothing rendered) give the same candidates.
    stored = stored_leaf_distance_transforms(lib, tree, renderer)
    assert stored is not None
    from_file = LeafDistanceTransforms(renderer, grid, tree, stored=stored)
    same = select_poses(matches, feats, **{**selection, "leaf_dts": from_file})
    for name in ("pose_id", "camera", "root_px", "pose", "score"):
        np.testing.assert_array_equal(getattr(same, name), getattr(cands, name), err_msg=name)
    assert not from_file._slot_of  # nothing went through the render cache
    # Cameras scored on threads give the same candidates.
    threaded = select_poses(matches, feats, **selection, n_threads=2)
    np.testing.assert_array_equal(threaded.pose_id, cands.pose_id)
    np.testing.assert_array_equal(threaded.score, cands.score)
    # The plain recipe gives the same: every match's poses in rank order, repeats included, then eq. 7 NMS over
    # all of them (the selection expands only as far as it needs and drops one camera's repeated poses first).
    want = _plain_selection(matches, feats, selection, model, grid, tree, leaf_dts)
    assert len(cands) < want["n_expanded"] / 2  # the expansion repeats poses: the shortcut is taken
    for name in ("pose_id", "camera", "root_px", "pose", "score"):
        np.testing.assert_array_equal(getattr(cands, name), want[name], err_msg=name)
    # A first expansion far too short for K_PosSel survivors grows until they are there: the same candidates.
    short = select_poses(matches, feats, **selection, max_candidates=5)
    np.testing.assert_array_equal(short.pose_id, cands.pose_id)
    np.testing.assert_array_equal(short.camera, cands.camera)
    # A wide u_PosSel suppresses most distinct poses: the expansion must grow past K_PosSel distinct ones.
    wide = {**selection, "u_pos_sel_cm": 6.0}
    got = select_poses(matches, feats, **wide, max_candidates=5)
    want = _plain_selection(matches, feats, wide, model, grid, tree, leaf_dts)
    assert len(got) == selection["k_pos_sel"]
    np.testing.assert_array_equal(got.pose_id, want["pose_id"])
    np.testing.assert_array_equal(got.camera, want["camera"])
    # Two cameras 90° apart proposing the same leaves: the same pose ids, other world poses; both cameras stay.
    twin = ([matches[0], matches[0]], [feats[0], feats[1]])
    every = {**selection, "k_pos_sel": 20 * len(matches[0])}
    got = select_poses(*twin, **every)
    want = _plain_selection(*twin, every, model, grid, tree, leaf_dts)
    assert set(got.camera) == {0, 1}
    for name in ("pose_id", "camera", "root_px", "pose", "score"):
        np.testing.assert_array_equal(getattr(got, name), want[name], err_msg=name)


def _plain_selection(matches, feats, selection, model, grid, tree, leaf_dts):
    from mvpose.estimate.camera_relative import world_pose_from_relative
    from mvpose.estimate.pose_selection import bidirectional_chamfer

    leaf0 = int(tree.level_offsets[-2])
    offsets = np.asarray(tree.leaf_offsets)
    cols = []
    for c, (m, f) in enumerate(zip(matches, feats, strict=True)):
        obs = bidirectional_chamfer(m, f, leaf_dts, selection["exemplar_size"])
        cols.append((np.full(len(m), c), m.node - leaf0, -obs, f.to_full(m.root_xy())))
    cam, leaf, score, root_px = (np.concatenate(x) for x in zip(*cols, strict=True))
    # §3.5: every pose of every match in eq. 6 rank order, eq. 7 NMS, the first K_PosSel survivors.
    order = np.argsort(-score, kind="stable")
    size = offsets[leaf + 1] - offsets[leaf]
    rows = np.repeat(order, size[order])
    first = np.repeat(offsets[leaf[order]] - np.cumsum(size[order]) + size[order], size[order])
    ids = np.asarray(tree.leaf_pose_ids)[first + np.arange(rows.size)]
    world = np.empty((len(ids), 13))
    for c in np.unique(cam[rows]):
        sel = cam[rows] == c
        root = np.broadcast_to(selection["approx_root"], (int(sel.sum()), 3))
        world[sel] = world_pose_from_relative(grid.poses(ids[sel]), root, feats[int(c)].camera)
    kp = keypoints(model, world, np.zeros((len(world), 3)))
    keep = nms_pose_distance(kp, selection["u_pos_sel_cm"], selection["k_pos_sel"])
    return {
        "pose_id": ids[keep],
        "camera": cam[rows[keep]],
        "root_px": root_px[rows[keep]],
        "pose": world[keep],
        "score": score[rows[keep]],
        "n_expanded": len(ids),
    }


def test_first_level_ancestors(tiny):
    *_, tree = tiny
    anc = first_level_ancestor(tree)
    n1 = int(tree.level_sizes[0])
    assert anc.min() == 0 and anc.max() == n1 - 1
    leaf0 = int(tree.level_offsets[-2])
    node = leaf0 + 5
    up = node
    while tree.parent[up] >= 0:
        up = tree.parent[up]
    assert anc[node] == up - int(tree.level_offsets[0])


def test_leaf_dt_cache_serves_more_leaves_than_its_capacity(tiny):
    config, _, model, grid, tree = tiny
    renderer = ExemplarRenderer(model, config.exemplars)
    cache = LeafDistanceTransforms(renderer, grid, tree, capacity=5)
    leaf0 = int(tree.level_offsets[-2])
    leaves = np.arange(leaf0, leaf0 + 12)
    direct = renderer.exemplars(grid.poses(tree.prototype[leaves])).dts

    def check(asked):
        dts, slot = cache.stack(asked)
        assert slot.shape == asked.shape and len(set(slot[np.unique(asked, return_index=True)[1]])) == len(set(asked))
        for a, sl in zip(asked, slot, strict=True):
            np.testing.assert_array_equal(dts[sl], direct[a - leaf0])

    check(leaves)  # more than the capacity in one call
    check(leaves[[2, 0, 2, 1]])  # repeats, served from the cache
    check(leaves[5:10])  # evicts the least recently used
    check(leaves[[0, 11, 3]])  # evicted ones come back right
    assert len(cache._slot_of) <= 12
    # Missing leaves rendered in chunks on threads: the same DTs in the same slots' order.
    many = np.arange(leaf0, min(leaf0 + 150, tree.n_nodes))
    want = renderer.exemplars(grid.poses(tree.prototype[many])).dts
    threaded = LeafDistanceTransforms(renderer, grid, tree, n_threads=3)
    assert len(many) >= 96  # three chunks of 32
    dts, slot = threaded.stack(many[::-1])
    for a, sl in zip(many[::-1], slot, strict=True):
        np.testing.assert_array_equal(dts[sl], want[a - leaf0])


def test_rank_order_is_the_prefix_of_a_stable_sort():
    """Partition + sort of the best matches equals the full stable ranking as far as selection reads it."""
    from mvpose.estimate.pose_selection import _rank_order

    rng = np.random.default_rng(9)
    for n, limit in ((5000, 300), (5000, 4999), (100, 500), (2000, 1)):
        score = rng.integers(0, 40, n).astype(np.float64) - 50.0  # many ties
        score[rng.random(n) < 0.05] = -np.inf
        n_s = rng.integers(1, 20, n)
        full = np.argsort(-score, kind="stable")
        got = _rank_order(score, n_s, limit)
        upto = int(np.searchsorted(np.cumsum(n_s[full]), limit)) + 1
        np.testing.assert_array_equal(got[:upto], full[:upto])
    score[3] = np.nan  # no partition with NaN: the full sort
    np.testing.assert_array_equal(_rank_order(score, n_s, 10), np.argsort(-score, kind="stable"))
