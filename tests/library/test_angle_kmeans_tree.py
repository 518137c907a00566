import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.library.angle_kmeans_tree import build_kmeans_tree, kmeans, kmeans_level_sizes, pose_features
from mvpose.library.exemplars import ExemplarRenderer, PoseArraySource
from mvpose.library.library_config import ExemplarConfig, TreeConfig
from tests.library.naive_exemplars import random_poses, refine


def test_features_wrap_psi():
    p = np.zeros((2, 13))
    p[0, 2] = np.pi - 1e-9
    p[1, 2] = -np.pi + 1e-9
    f = pose_features(p)
    assert f.shape == (2, 14) and np.allclose(f[0], f[1], atol=1e-8)
    with pytest.raises(ValueError, match="13"):
        pose_features(np.zeros((2, 12)))


def test_level_sizes_follow_hybrid():
    assert kmeans_level_sizes(TreeConfig(n_star=20000, branching=10, l_star=3, levels=4)) == [200, 2000, 20000, 200000]


def test_kmeans_separates_blobs():
    rng = np.random.default_rng(4)
    x = np.concatenate([rng.normal(c, 0.1, (50, 3)) for c in ([0, 0, 0], [5, 0, 0], [0, 5, 0])])
    labels, _cent, _ = kmeans(x, 3, rng)
    for b in range(3):
        assert np.unique(labels[b * 50 : (b + 1) * 50]).size == 1
    assert np.unique(labels).size == 3


def test_kmeans_tree_invariants():
    rng = np.random.default_rng(9)
    poses = refine(rng, random_poses(rng, 40), 5, 6.0)
    src = PoseArraySource(ExemplarRenderer(load_body_model(), ExemplarConfig()), poses)
    sizes = [4, 40, 120]
    t = build_kmeans_tree(src, sizes, seed=1)
    assert t.n_levels == 3 and t.n_poses == 240 and t.level_sizes[0] == 4
    assert abs(t.level_sizes[1] - 40) <= 8 and abs(t.level_sizes[2] - 120) <= 24
    x = pose_features(poses)
    for s in t.leaf_nodes:
        members = t.poses_of_leaf(s)
        assert np.all(t.leaf_of_pose[members] == s)
        centroid = x[members].mean(0)
        assert t.prototype[s] == members[np.argmin(((x[members] - centroid) ** 2).sum(1))]
    for node in range(t.n_nodes):
        for c in t.children(node):
            assert t.parent[c] == node
    assert np.all(t.pose_distance >= 0) and t.pose_distance[t.prototype[t.leaf_nodes]].max() == 0.0
