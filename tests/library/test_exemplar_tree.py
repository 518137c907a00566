import itertools

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.library.exemplar_tree import ExemplarTree, beam_assign, build_hybrid_tree, build_top_tree
from mvpose.library.exemplars import ExemplarRenderer, PoseArraySource, chamfer_matrix
from mvpose.library.library_config import ExemplarConfig, TreeConfig
from tests.library.naive_exemplars import exact_chamfer, random_poses, reference_beam, refine

CFG = TreeConfig(n_star=80, branching=4, l_star=2, levels=3, seed=0)


@pytest.fixture(scope="module")
def library():
    """80 coarse poses, each with 7 neighbours within ±6°: 640 allowable poses."""
    rng = np.random.default_rng(7)
    poses = refine(rng, random_poses(rng, 80), 7, 6.0)
    src = PoseArraySource(ExemplarRenderer(load_body_model(), ExemplarConfig()), poses)
    return src, np.arange(0, 640, 8)


@pytest.fixture(scope="module")
def tree(library):
    src, coarse = library
    calls = []
    t = build_hybrid_tree(src, coarse, CFG, chunk_size=200, progress=lambda s, d, n: calls.append((s, d, n)))
    return t, calls


def test_tree_invariants(tree, library):
    t, calls = tree
    _src, coarse = library
    assert t.n_levels == 3 and t.n_poses == 640
    sizes = t.level_sizes
    assert sizes[0] == 20 and sizes[1] == 80  # N*/B, N*
    assert 80 <= sizes[2] <= 80 * 4
    assert np.array_equal(t.level, np.repeat([1, 2, 3], sizes))
    for node in range(t.n_nodes):
        for c in t.children(node):
            assert t.parent[c] == node and t.level[c] == t.level[node] + 1
    seen = np.concatenate([t.poses_of_leaf(s) for s in t.leaf_nodes])
    assert np.array_equal(np.sort(seen), np.arange(640))
    for s in t.leaf_nodes:
        assert np.all(t.leaf_of_pose[t.poses_of_leaf(s)] == s)
        assert t.prototype[s] in t.poses_of_leaf(s)  # the prototype is one of its poses
    # level-L* prototypes are the coarse poses, each once
    assert np.array_equal(np.sort(t.prototype[sizes[0] : sizes[0] + 80]), coarse)
    # a parent's prototype is one of its children's
    for node in range(sizes[0]):
        assert t.prototype[node] in t.prototype[t.children(node)]
    # progress advances per chunk of every phase and ends at its total
    steps = list(dict.fromkeys(c[0] for c in calls))
    assert steps == ["coarse exemplars", "top tree", "assignment", "sub-trees"]
    for s in steps:
        mine = [(d, n) for name, d, n in calls if name == s]
        assert mine[0][0] == 0 and mine[-1][0] == mine[-1][1] and len({n for _, n in mine}) == 1
        assert all(a[0] < b[0] for a, b in itertools.pairwise(mine))
    assert next(n for name, _, n in calls if name == "assignment") == 4  # 640 poses in chunks of 200
    assert t.contours.counts.min() > 0


def test_leaf_poses_within_matching_tolerance(tree, library):
    """Every pose's exemplar lies within a few px (at 60 px/m, 1 px ~ 1.7 cm) of its leaf prototype."""
    t, _ = tree
    src, _ = library
    d = t.pose_distance
    # independent recomputation for a sample of poses
    rng = np.random.default_rng(0)
    ids = rng.choice(640, 40, replace=False)
    ex = src.render(np.concatenate([ids, t.prototype[t.leaf_of_pose[ids]]]))
    D = chamfer_matrix(ex, ex, np.arange(40), np.arange(40, 80))
    np.testing.assert_allclose(d[ids], np.diag(D), rtol=1e-5, atol=1e-6)
    assert d.mean() <= 1.0 and d.max() <= 4.0


def test_beam_assignment_agrees_with_brute_force(library):
    src, coarse = library
    ce = src.render(coarse)
    _, top = build_top_tree(ce, CFG)
    queries = src.render(np.arange(640))
    pos, dist = beam_assign(top, ce, queries, beam=3)
    D = chamfer_matrix(queries, ce)
    brute = D.argmin(1)
    agree = pos == brute
    assert agree.mean() >= 0.95
    np.testing.assert_allclose(dist, D[np.arange(640), pos], rtol=1e-5)
    assert np.all(dist - D.min(1) <= 1.0)  # a miss picks a prototype at most 1 px worse
    pos8, _ = beam_assign(top, ce, queries)  # the default beam (8) is exact here
    assert np.array_equal(D[np.arange(640), pos8], D.min(1))
    # hints: the true nearest as hint makes the search exact
    pos_h, _ = beam_assign(top, ce, queries, beam=1, hints=brute[:, None])
    assert np.array_equal(D[np.arange(640), pos_h], D.min(1))


def test_bounded_beam_search_equals_the_plain_one(library):
    """Bounded sums and the previous query's beam visited first change no node and no distance."""
    src, coarse = library
    ce = src.render(coarse)
    _, top = build_top_tree(ce, CFG)
    queries = src.render(np.arange(640))
    D = exact_chamfer(queries, ce)
    for beam in (1, 3, 8):
        pos, dist = beam_assign(top, ce, queries, beam=beam)
        ref_pos, ref_dist = reference_beam(D, top, beam)
        np.testing.assert_array_equal(pos, ref_pos)
        np.testing.assert_array_equal(dist, ref_dist)


def test_arrays_round_trip_and_rejects_broken(tree):
    t, _ = tree
    a = t.to_arrays()
    t2 = ExemplarTree.from_arrays({k: v.copy() for k, v in a.items()})
    for k, v in t2.to_arrays().items():
        np.testing.assert_array_equal(v, a[k])
    bad = {k: v.copy() for k, v in a.items()}
    bad["leaf_of_pose"][0] = (bad["leaf_of_pose"][0] + 1 - t.level_offsets[-2]) % t.level_sizes[-1] + t.level_offsets[
        -2
    ]
    with pytest.raises(ValueError, match="leaf_of_pose"):
        ExemplarTree.from_arrays(bad)
    bad = {k: v.copy() for k, v in a.items()}
    bad["parent"][-1] = 0
    with pytest.raises(ValueError, match=r"parent|children"):
        ExemplarTree.from_arrays(bad)
    with pytest.raises(ValueError, match="missing"):
        ExemplarTree.from_arrays({"level": a["level"]})


def test_parallel_build_is_identical(tree, library):
    src, coarse = library
    t2 = build_hybrid_tree(src, coarse, CFG, chunk_size=200, n_jobs=2)
    for k, v in tree[0].to_arrays().items():
        np.testing.assert_array_equal(t2.to_arrays()[k], v)


def test_deeper_tree_and_input_checks(library):
    src, coarse = library
    cfg = TreeConfig(n_star=80, branching=3, l_star=1, levels=3)
    t = build_hybrid_tree(src, coarse, cfg, chunk_size=1000)
    assert t.n_levels == 3 and t.level_sizes[0] == 80
    assert t.level_sizes[1] <= 80 * 3 and t.level_sizes[2] <= 80 * 9
    with pytest.raises(ValueError, match="distinct"):
        build_hybrid_tree(src, [0, 0], CFG)
    with pytest.raises(ValueError, match="coarse_ids"):
        build_hybrid_tree(src, [640], CFG)
