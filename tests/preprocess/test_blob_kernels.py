"""The 26-connected components of the blob search against scipy.ndimage."""

import numpy as np
import pytest
from scipy import ndimage

from mvpose.preprocess._blob_kernels import label_components


@pytest.mark.parametrize("seed", range(4))
def test_labels_counts_and_boxes_equal_scipys(seed):
    rng = np.random.default_rng(seed)
    for _ in range(60):
        shape = tuple(int(v) for v in rng.integers(1, 16, 3))
        occ = (rng.random(shape) < rng.uniform(0.02, 0.6)).astype(np.uint8) * rng.integers(1, 3)
        want, n = ndimage.label(occ != 0, structure=np.ones((3, 3, 3), bool))
        labels, m, counts, lo, hi = label_components(occ.astype(np.uint8))
        assert m == n
        np.testing.assert_array_equal(labels, want)  # the same numbers, in order of first appearance
        np.testing.assert_array_equal(counts[1:], np.bincount(want.ravel(), minlength=n + 1)[1:])
        assert counts[0] == 0
        for lab, box in enumerate(ndimage.find_objects(want), start=1):
            assert tuple(lo[lab]) == tuple(s.start for s in box)
            assert tuple(hi[lab]) == tuple(s.stop for s in box)


def test_diagonal_neighbours_join_and_a_gap_separates():
    occ = np.zeros((5, 5, 5), np.uint8)
    occ[0, 0, 0] = occ[1, 1, 1] = occ[2, 2, 2] = 1  # corner to corner: one component
    occ[4, 4, 4] = 1  # two voxels away: another
    occ[0, 4, 0] = occ[1, 4, 1] = 1  # joined along an edge: a third
    labels, n, counts, lo, hi = label_components(occ)
    assert n == 3
    assert labels[0, 0, 0] == labels[2, 2, 2] == 1 and labels[0, 4, 0] == labels[1, 4, 1] == 2
    assert labels[4, 4, 4] == 3
    np.testing.assert_array_equal(counts, [0, 3, 2, 1])
    np.testing.assert_array_equal(lo[1], [0, 0, 0])
    np.testing.assert_array_equal(hi[1], [3, 3, 3])


def test_many_components_grow_the_union_find():
    occ = np.zeros((40, 40, 40), np.uint8)
    occ[::2, ::2, ::2] = 1  # 8 000 isolated voxels
    labels, n, counts, _, _ = label_components(occ)
    assert n == 8000 and labels.max() == 8000 and (counts[1:] == 1).all()
    empty = label_components(np.zeros((3, 4, 5), np.uint8))
    assert empty[1] == 0 and not empty[0].any()
