import numpy as np
import pytest

from mvpose.body.body_model import load_body_model
from mvpose.library.appearance_clustering import _candidates, cluster_exemplars, cluster_levels
from mvpose.library.exemplars import ExemplarRenderer, chamfer_matrix
from mvpose.library.library_config import ExemplarConfig
from tests.library.naive_exemplars import exact_chamfer, random_poses, reference_kmedoids


@pytest.fixture(scope="module")
def planted():
    """4 very different poses, each with 15 small perturbations (±3°): 60 exemplars."""
    rng = np.random.default_rng(11)
    centres = np.radians(
        np.array(
            [
                [90, 90, 0, 0, 0, 0, 10, 0, 10, 0, 10, 0, 10],
                [90, 90, 90, 0, 0, 90, 130, 0, 0, 90, 130, 0, 0],
                [90, 90, 0, 0, 0, 0, 90, 0, 0, 0, 90, 0, 0],
                [90, 90, 45, 0, 0, 90, 60, 0, 120, -30, 20, 0, 100],
            ],
            dtype=float,
        )
    )
    poses = np.repeat(centres, 15, axis=0) + np.radians(rng.uniform(-3, 3, (60, 13))) * (np.arange(13) >= 2)
    ex = ExemplarRenderer(load_body_model(), ExemplarConfig()).exemplars(poses)
    return ex, np.repeat(np.arange(4), 15)


def _purity(labels, truth):
    return all(np.unique(truth[labels == c]).size == 1 for c in np.unique(labels))


def test_recovers_planted_clusters(planted):
    ex, truth = planted
    cl = cluster_exemplars(ex, 4, seed=0)
    assert cl.n_clusters == 4 and _purity(cl.labels, truth)
    assert np.unique(cl.labels).size == 4
    D = chamfer_matrix(ex)
    np.testing.assert_allclose(cl.distances, D[np.arange(60), cl.prototypes[cl.labels]], rtol=1e-5)
    # minimax prototype: brute force over the members of each cluster
    for c in range(4):
        m = np.flatnonzero(cl.labels == c)
        sub = D[np.ix_(m, m)]
        assert sub.max(1)[np.flatnonzero(m == cl.prototypes[c])[0]] == pytest.approx(sub.max(1).min(), rel=1e-6)


def test_beats_random_partition():
    rng = np.random.default_rng(2)
    ex = ExemplarRenderer(load_body_model(), ExemplarConfig()).exemplars(random_poses(rng, 150))
    D = chamfer_matrix(ex)
    k = 15
    cl = cluster_exemplars(ex, k, seed=1, prototype="mean")
    cost = cl.mean_distance
    for _trial in range(5):  # random partitions with their best (mean) medoids
        lab = rng.permutation(np.arange(150) % k)
        rc = np.mean([D[np.ix_(lab == c, lab == c)].mean(1).min() for c in range(k)])
        assert cost < 0.75 * rc
    # sampled medoid candidates and few candidates still give a sane partition
    cl2 = cluster_exemplars(ex, k, seed=1, medoid_sample=4, n_candidates=3)
    assert cl2.mean_distance < 1.5 * cost


def test_degenerate_sizes_and_errors(planted):
    ex, _ = planted
    one = cluster_exemplars(ex, 100, members=np.arange(5))
    np.testing.assert_array_equal(one.labels, np.arange(5))
    single = cluster_exemplars(ex, 1)
    assert np.all(single.labels == 0) and single.n_clusters == 1
    with pytest.raises(ValueError, match="prototype"):
        cluster_exemplars(ex, 2, prototype="median")
    with pytest.raises(ValueError, match="n_clusters"):
        cluster_exemplars(ex, 0)
    with pytest.raises(ValueError, match="members"):
        cluster_exemplars(ex, 2, members=[0, 999])


def test_cluster_levels_nests(planted):
    ex, truth = planted
    hier = cluster_levels(ex, [8, 2], seed=3)
    (l0, p0), (l1, p1) = hier
    assert l0.size == 60 and p0.size == 8 and l1.size == 8 and p1.size == 2
    assert np.all(np.isin(p1, p0))  # prototypes of the level above are members below
    assert _purity(l0, truth)


@pytest.mark.parametrize(("k", "seed", "sample"), [(6, 0, 256), (14, 1, 5)])
def test_bounded_kernels_equal_the_plain_algorithm(k, seed, sample):
    """The kernels' early stops (bounded sums, the current medoid's cost as a bound, far members first)
    give exactly the labels, prototypes and distances of plain k-medoids on the full distance matrix."""
    rng = np.random.default_rng(4)
    ex = ExemplarRenderer(load_body_model(), ExemplarConfig()).exemplars(random_poses(rng, 110))
    D = exact_chamfer(ex, ex)
    cl = cluster_exemplars(ex, k, seed=seed, medoid_sample=sample)
    uniforms = np.random.default_rng(seed).random(k)
    lab, med, dist = reference_kmedoids(D, k, uniforms, lambda m: _candidates(ex, m, 24), sample=sample)
    np.testing.assert_array_equal(cl.labels, lab)
    np.testing.assert_array_equal(cl.prototypes, med)
    np.testing.assert_array_equal(cl.distances, dist.astype(np.float32))
