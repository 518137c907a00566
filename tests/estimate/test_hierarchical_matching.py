import shutil
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.estimate import _matching_kernels as K
from mvpose.estimate.estimate_config import MatchingConfig
from mvpose.estimate.hierarchical_matching import (
    HierarchicalMatcher,
    _unique_candidates,
    grid_locations,
    level_shifts,
    matcher_from_library,
    non_maximum_suppression,
    top_k_indices,
)
from mvpose.estimate.padded_contours import PaddedContours
from mvpose.library.build import open_library
from mvpose.library.exemplar_tree import ExemplarTree
from mvpose.library.exemplars import ExemplarRenderer, chamfer_matrix
from mvpose.library.library_config import load_library_config
from mvpose.models.matching_likelihoods import MatchingLikelihoods
from mvpose.render.edges import distance_transform, silhouette_edges

TINY = Path(__file__).resolve().parents[2] / "configs" / "library" / "tiny.toml"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, tiny_library_path):
    config = load_library_config(TINY)
    path = tmp_path_factory.mktemp("lib") / "tiny.h5"
    shutil.copy(tiny_library_path, path)
    lib = open_library(path)
    return config, lib, matcher_from_library(lib, MatchingConfig())


def _hand_tree() -> ExemplarTree:
    """1 root, 2 children, 4 leaves; node k's contour is the single point (k, 0) of a 5x5 exemplar."""
    level = [1, 2, 2, 3, 3, 3, 3]
    parent = [-1, 0, 0, 1, 1, 2, 2]
    first_child = [1, 3, 5, 0, 0, 0, 0]
    n_children = [2, 2, 2, 0, 0, 0, 0]
    pts = np.array([[k % 5, 0] for k in range(7)], dtype=np.int16)
    return ExemplarTree(
        level, parent, first_child, n_children, [0, 0, 2, 0, 1, 2, 3], np.arange(8), pts, [0, 1, 3, 7],
        np.arange(5), np.arange(4), np.arange(3, 7), np.zeros(4, np.float32),
    )  # fmt: skip


def _hand_model(rng, n_bins=8, width=0.5) -> MatchingLikelihoods:
    def dens(*shape):
        a = rng.uniform(0.1, 1.0, shape)
        return a / (a.sum(axis=-1, keepdims=True) * width)

    return MatchingLikelihoods(
        width, dens(n_bins), dens(n_bins), dens(2, n_bins, n_bins), dens(2, n_bins, n_bins), dens(2, n_bins, n_bins),
        0.05, np.array([0.05, 0.3, 0.4]), np.zeros(3), np.ones((3, 3)),
    )  # fmt: skip


def test_chamfer_kernel_against_brute_force():
    rng = np.random.default_rng(0)
    dt = rng.uniform(0, 10, (40, 50)).astype(np.float32)
    counts = rng.integers(0, 12, 6)
    offsets = np.r_[0, np.cumsum(counts)].astype(np.int64)
    points = rng.integers(-15, 15, (offsets[-1], 2)).astype(np.int32)
    nodes = rng.integers(0, 6, 300).astype(np.int64)
    xs = rng.integers(-40, 90, 300).astype(np.int32)  # inside, near and past the padded border
    ys = rng.integers(-40, 80, 300).astype(np.int32)
    out = np.empty(300)
    contours = PaddedContours(points, offsets)
    padded, stride, lin = contours.padded(dt, 7.5)
    K.chamfer_candidates_padded(
        dt, padded, contours.pad, stride, lin, contours.box, offsets, points, nodes, xs, ys, 7.5, out
    )  # fmt: skip
    for k in range(300):
        p = np.add(points[offsets[nodes[k]] : offsets[nodes[k] + 1]], [xs[k], ys[k]])
        if len(p) == 0:
            assert out[k] == 7.5
            continue
        inside = (p[:, 0] >= 0) & (p[:, 0] < 50) & (p[:, 1] >= 0) & (p[:, 1] < 40)
        vals = np.where(inside, dt[np.clip(p[:, 1], 0, 39), np.clip(p[:, 0], 0, 49)], 7.5)
        assert out[k] == pytest.approx(vals.mean(), rel=1e-6)


def test_padded_chamfer_matches_brute_force_also_past_the_border(tiny):
    """The matcher's padded-DT chamfer (linear offsets, penalty border) against a per-point brute force."""
    _, _, m = tiny
    rng = np.random.default_rng(10)
    dt = rng.uniform(0, 10, (70, 90)).astype(np.float32)
    nodes = rng.integers(0, m.tree.n_nodes, 2000)
    # Anchors inside, near the border and far outside (past the pad: the bounds-checked path).
    xs = rng.integers(-m.contours.pad - 60, 90 + m.contours.pad + 60, 2000)
    ys = rng.integers(-m.contours.pad - 60, 70 + m.contours.pad + 60, 2000)
    got = m.chamfer(dt, nodes, xs, ys)
    pen = m.outside_penalty_px
    for k in range(2000):
        c = m.contours
        p = c.points[c.offsets[nodes[k]] : c.offsets[nodes[k] + 1]] + np.array([xs[k], ys[k]])
        inside = (p[:, 0] >= 0) & (p[:, 0] < 90) & (p[:, 1] >= 0) & (p[:, 1] < 70)
        vals = np.where(inside, dt[np.clip(p[:, 1], 0, 69), np.clip(p[:, 0], 0, 89)].astype(np.float64), pen)
        assert got[k] == pytest.approx(vals.mean() if len(p) else pen, rel=1e-12)
    # A wider image later re-lays the offsets (a new stride); the same image gives the same sums.
    stride = m.contours.stride
    m.chamfer(np.zeros((70, stride + 50), np.float32), nodes[:5], xs[:5], ys[:5])
    assert m.contours.stride > stride
    np.testing.assert_array_equal(m.chamfer(dt, nodes, xs, ys), got)


def test_unique_children_equal_expanding_then_deduplicating(tiny):
    """The one-pass de-duplication gives the candidates, order and parents of expand + sort-based de-dup."""
    _, _, m = tiny
    assert m._children_ascending
    rng = np.random.default_rng(11)
    for level in range(1, m.tree.n_levels):
        lo, hi = int(m.tree.level_offsets[level - 1]), int(m.tree.level_offsets[level])
        n = 400
        nodes = rng.integers(lo, min(hi, lo + 6), n)  # few nodes: many parents share one
        step = m.grid_px[level - 1]
        xs = (rng.integers(0, 8, n) * step).astype(np.int32)
        ys = (rng.integers(0, 8, n) * step).astype(np.int32)
        score = rng.integers(0, 4, n).astype(np.float64)  # many ties: the lower parent index must win
        got = m.unique_children(level, nodes, xs, ys, score)
        cn, cx, cy, cp = m.children_of(level, nodes, xs, ys)
        want = _unique_candidates(cn, cx, cy, cp, score)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
        assert got[0].size < cn.size  # there were repeats to drop


def test_padded_chamfer_on_runs_of_one_node_is_bit_identical_to_a_sequential_sum(tiny):
    """Candidates grouped by node (as the traversal gives them) take the side-by-side sums of 8 and 4;
    each must equal its own in-order float64 sum exactly, also where a run mixes anchors past the border."""
    _, _, m = tiny
    rng = np.random.default_rng(21)
    dt = rng.uniform(0, 10, (70, 90)).astype(np.float32)
    has = np.flatnonzero(np.diff(m.contours.offsets) > 0)
    runs = rng.integers(1, 20, 60)  # run lengths 1 … 19: the 8-, 4- and 1-wide paths and their tails
    nodes = np.repeat(rng.choice(has, runs.size), runs)
    n = nodes.size
    xs = rng.integers(-20, 110, n)
    ys = rng.integers(-20, 90, n)
    far = rng.random(n) < 0.05  # a few anchors past the pad break runs into the checked path
    xs[far] += 500
    got = m.chamfer(dt, nodes, xs, ys)
    c, pen = m.contours, m.outside_penalty_px
    for k in range(n):
        p = c.points[c.offsets[nodes[k]] : c.offsets[nodes[k] + 1]] + np.array([xs[k], ys[k]])
        s = 0.0
        for x, y in p.tolist():
            s += float(dt[y, x]) if 0 <= x < 90 and 0 <= y < 70 else pen
        assert got[k] == s / len(p), k


def test_order_within_nodes_equals_lexsort_and_detects_ungrouped_input():
    rng = np.random.default_rng(13)
    out = np.empty(3000, np.int64)
    for n_nodes in (40, 1500):  # large groups (merge sort) and small ones (insertion sort)
        nodes = np.sort(rng.integers(0, n_nodes, 3000))
        score = rng.integers(0, 6, 3000).astype(np.float64)  # ties: stable
        assert K.order_within_nodes(nodes, score, out)
        np.testing.assert_array_equal(out, np.lexsort((-score, nodes)))
    assert not K.order_within_nodes(nodes[::-1].copy(), score, out)
    # Groups of every size around the merge sort's runs (16) and the insertion limit (32), with NaN and ±inf:
    # each large group in numpy's stable order of -score (NaN last).
    for trial in range(40):
        m = int(rng.integers(1, 2500))
        g_nodes = np.sort(rng.integers(0, int(rng.integers(1, 40)), m))
        g_score = rng.normal(size=m) if trial % 2 else rng.integers(0, 4, m).astype(np.float64)
        g_score[rng.random(m) < 0.05] = np.nan
        g_score[rng.random(m) < 0.05] = np.inf
        g_score[rng.random(m) < 0.05] = -np.inf
        got = np.empty(m, np.int64)
        assert K.order_within_nodes(g_nodes, g_score, got)
        starts = np.flatnonzero(np.r_[True, g_nodes[1:] != g_nodes[:-1], True])
        for a, b in pairwise(starts.tolist()):
            if b - a > 32:
                np.testing.assert_array_equal(got[a:b], a + np.argsort(-g_score[a:b], kind="stable"))
    # NMS keeps the same candidates on grouped and on shuffled input (the lexsort fallback); distinct scores.
    xs, ys = rng.integers(0, 30, 3000), rng.integers(0, 30, 3000)
    score = rng.permutation(3000).astype(np.float64)
    keep = non_maximum_suppression(nodes, xs, ys, score, 2.0)
    perm = rng.permutation(3000)
    keep_shuffled = non_maximum_suppression(nodes[perm], xs[perm], ys[perm], score[perm], 2.0)
    assert 40 <= keep.size < 3000
    np.testing.assert_array_equal(np.sort(perm[keep_shuffled]), keep)


def test_best_k_equals_a_stable_sort_with_ties():
    rng = np.random.default_rng(12)
    for n, k in ((1000, 10), (1000, 999), (50, 50), (50, 80), (30, 0)):
        score = rng.integers(0, 5, n).astype(np.float64)
        want = np.sort(np.argsort(-score, kind="stable")[:k])
        np.testing.assert_array_equal(top_k_indices(score, k), want)


def test_grids_shifts_and_child_expansion():
    np.testing.assert_array_equal(level_shifts(6, 3), [-3, 0, 3])
    np.testing.assert_array_equal(level_shifts(3, 1), [-1, 0, 1])
    np.testing.assert_array_equal(level_shifts(1, 1), [0])
    gx, gy = grid_locations((2, 3, 14, 9), 6)
    assert sorted(set(gx)) == [2, 8, 14] and sorted(set(gy)) == [3, 9] and gx.size == 6
    m = HierarchicalMatcher(_hand_tree(), (5, 5), (6, 3, 1), (0.0, 0.0, 0.0))
    cn, cx, cy, cp = m.children_of(1, [0, 0], [10, 20], [5, 7])
    expect = {(c, x + dx, y + dy, k) for k, (x, y) in enumerate([(10, 5), (20, 7)]) for c in (1, 2)
              for dx in (-3, 0, 3) for dy in (-3, 0, 3)}  # fmt: skip
    assert set(zip(cn.tolist(), cx.tolist(), cy.tolist(), cp.tolist(), strict=True)) == expect
    assert cn.size == len(expect)
    with pytest.raises(ValueError, match="one value per tree level"):
        HierarchicalMatcher(_hand_tree(), (5, 5), (6, 3), (0.0, 0.0))


def test_posterior_recursion_matches_eq5():
    rng = np.random.default_rng(1)
    lk = _hand_model(rng)
    m = HierarchicalMatcher(_hand_tree(), (5, 5), (6, 3, 1), (0.0, 0.0, 0.0), likelihoods=lk)
    o = rng.uniform(0, 5, (20, 3))
    p1 = m.posterior(1, o[:, 0])
    p2 = m.posterior(2, o[:, 1], o[:, 0], p1)
    p3 = m.posterior(3, o[:, 2], o[:, 1], p2)

    def b(v):
        return min(int(v / 0.5), 7)

    for k in range(20):
        prior = lk.prior_level1
        alpha = (1 - prior) / prior * lk.level1_neg[b(o[k, 0])] / lk.level1_pos[b(o[k, 0])]
        post = 1 / (1 + alpha)
        assert p1[k] == pytest.approx(post, rel=1e-12)
        for lev, got in ((2, p2), (3, p3)):
            i, j = b(o[k, lev - 2]), b(o[k, lev - 1])
            q = lk.p_plus_given_plus[lev - 1]
            den = post * lk.trans_pp[lev - 2, i, j] * q
            alpha = (post * lk.trans_mp[lev - 2, i, j] * (1 - q) + (1 - post) * lk.trans_mm[lev - 2, i, j]) / den
            post = 1 / (1 + alpha)
            assert got[k] == pytest.approx(post, rel=1e-12)


def test_nms_against_brute_force():
    rng = np.random.default_rng(2)
    nodes = rng.integers(0, 3, 200)
    xs, ys = rng.integers(0, 15, 200), rng.integers(0, 15, 200)
    score = rng.uniform(size=200)
    for radius in (2.0, 0.0, 1.5, 3.7, -1.0):
        keep = set(non_maximum_suppression(nodes, xs - 5, ys - 7, score, radius).tolist())  # negative pixels too
        expect = set()
        for k in np.argsort(-score):
            if not any(
                nodes[q] == nodes[k] and abs(xs[q] - xs[k]) <= radius and abs(ys[q] - ys[k]) <= radius for q in expect
            ):
                expect.add(int(k))
        assert keep == expect, radius
    # The stamped suppression equals the pairwise kernel on the same order.
    order = np.lexsort((-score, nodes))
    a, b = np.zeros(200, bool), np.zeros(200, bool)
    K.suppress_per_node(order, nodes, xs, ys, 2.0, a)
    K.suppress_per_node_stamped(order, nodes, xs, ys, 2.0, b)
    np.testing.assert_array_equal(a, b)


def _planted(tiny, leaf, offset, size=160):
    config, _, m = tiny
    renderer = ExemplarRenderer(load_body_model(), config.exemplars)
    from mvpose.library.pose_grid import PoseGrid

    grid = PoseGrid.build(config.grid, load_body_model())
    mask = renderer.masks(grid.poses([m.tree.prototype[leaf]]))[0]
    img = np.zeros((size, size), np.uint8)
    ox, oy = offset
    img[oy : oy + mask.shape[0], ox : ox + mask.shape[1]] = mask
    dt = distance_transform(silhouette_edges(img))
    w, h = config.exemplars.width_px, config.exemplars.height_px
    anchor = np.array([ox + (w - 1) // 2, oy + (h - 1) // 2])
    return dt, anchor, renderer, grid


def test_traversal_finds_planted_exemplar(tiny):
    _, _, m = tiny
    rng = np.random.default_rng(4)
    leaves = m.tree.leaf_nodes
    for leaf in rng.choice(leaves, 4, replace=False):
        offset = rng.integers(20, 40, 2)
        dt, anchor, renderer, grid = _planted(tiny, int(leaf), offset)
        roi = (anchor[0] - 12, anchor[1] - 12, anchor[0] + 12, anchor[1] + 12)
        r = m.match(dt, roi)
        assert len(r) > 0 and r.n_survivors[-1] >= len(r)
        top = int(r.node[0])
        assert abs(int(r.x[0]) - anchor[0]) <= 1 and abs(int(r.y[0]) - anchor[1]) <= 1
        protos = renderer.exemplars(grid.poses(m.tree.prototype[[top, int(leaf)]]))
        assert top == leaf or chamfer_matrix(protos)[0, 1] < 1.0
        assert float(r.chamfer[0]) <= 0.5
        # the planted leaf itself is detected at its location
        hit = (r.node == leaf) & (np.abs(r.x - anchor[0]) <= 1) & (np.abs(r.y - anchor[1]) <= 1)
        assert hit.any()
        np.testing.assert_allclose(r.root_xy()[0] - [r.x[0], r.y[0]], [0.5, 0.5])


def test_match_validates_inputs(tiny):
    _, _, m = tiny
    with pytest.raises(ValueError, match="roi"):
        m.match(np.zeros((50, 50), np.float32), (10, 10, 5, 20))
    with pytest.raises(ValueError, match="2-D"):
        m.match(np.zeros(50, np.float32), (0, 0, 5, 5))
    r = m.match(np.full((50, 50), 30.0, np.float32), (10, 10, 30, 30))  # nothing matches
    assert len(r) == 0 and r.n_candidates[0] > 0


def test_a_beam_per_level_caps_each_level_on_its_own(tiny):
    _, lib, m = tiny
    leaf = int(m.tree.leaf_nodes[5])
    dt, anchor, _, _ = _planted(tiny, leaf, np.array([30, 34]))
    roi = (anchor[0] - 15, anchor[1] - 15, anchor[0] + 15, anchor[1] + 15)
    free = m.match(dt, roi)
    n = [int(v) for v in free.n_survivors]
    assert len(n) == m.tree.n_levels and min(n) > 4

    def matched(beam):
        return matcher_from_library(lib, MatchingConfig(max_survivors_per_level=beam)).match(dt, roi)

    def same(a, b):
        for name in ("node", "x", "y", "chamfer", "n_candidates", "n_survivors"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)

    # Caps that never bind leave the search as it was; one cap per level equal to a single cap is that cap.
    same(matched(tuple(v + 1 for v in n)), free)
    one = max(2, n[-1] // 2)
    same(matched((one,) * len(n)), matched(one))
    # A cap at level 2 alone: level 2 keeps exactly that many, the later levels search fewer candidates.
    cap2 = n[1] // 3
    narrow = matched((n[0], cap2, *n[2:]))
    assert narrow.n_survivors[0] == n[0] and narrow.n_survivors[1] == cap2
    assert narrow.n_candidates[2] < free.n_candidates[2]
    assert all(int(s) <= c for s, c in zip(narrow.n_survivors, (n[0], cap2, *n[2:]), strict=True))
    with pytest.raises(ValueError, match="one number"):
        matcher_from_library(lib, MatchingConfig(max_survivors_per_level=(10,) * (len(n) - 1)))
