import numpy as np
import pytest
from scipy import ndimage

from mvpose.render.edges import distance_transform, silhouette_edges


def _random_mask(rng, h=90, w=120) -> np.ndarray:
    noise = ndimage.gaussian_filter(rng.standard_normal((h, w)), 4.0)
    return (noise > 0.02).astype(np.uint8) * 255


def _naive_edges(mask, border_is_edge) -> np.ndarray:
    m = mask > 0
    pad = np.pad(m, 1, constant_values=not border_is_edge)
    outside = ~pad[:-2, 1:-1] | ~pad[2:, 1:-1] | ~pad[1:-1, :-2] | ~pad[1:-1, 2:]
    return m & outside


@pytest.mark.parametrize("border_is_edge", [False, True])
def test_edges_are_mask_pixels_with_an_outside_4_neighbour(border_is_edge):
    rng = np.random.default_rng(11)
    mask = _random_mask(rng)
    edges = silhouette_edges(mask, border_is_edge=border_is_edge)
    assert edges.dtype == np.uint8 and set(np.unique(edges)) <= {0, 255}
    np.testing.assert_array_equal(edges > 0, _naive_edges(mask, border_is_edge))
    # bool input gives the same
    np.testing.assert_array_equal(silhouette_edges(mask > 0, border_is_edge), edges)


def test_distance_transform_matches_scipy_edt():
    rng = np.random.default_rng(12)
    edges = silhouette_edges(_random_mask(rng))
    dt = distance_transform(edges)
    assert dt.dtype == np.float32 and dt.shape == edges.shape
    ref = ndimage.distance_transform_edt(edges == 0)
    # exact: the float32 of the exact distance, as scipy's (float64) rounded
    np.testing.assert_array_equal(dt, ref.astype(np.float32))
    assert (dt[edges > 0] == 0).all()


def test_distance_transform_is_reproducible_across_threads():
    """The same image gives the same bits on every call, also from several threads at once (the features'
    DT decides ties in the matching; OpenCV's precise DT differs between calls in the last bit)."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(13)
    images = [silhouette_edges(_random_mask(rng)) for _ in range(6)]
    want = [distance_transform(e) for e in images]
    with ThreadPoolExecutor(4) as pool:
        for _ in range(5):
            got = list(pool.map(distance_transform, images))
            for g, w in zip(got, want, strict=True):
                np.testing.assert_array_equal(g, w)


def test_distance_transform_without_edges_is_finite():
    dt = distance_transform(np.zeros((30, 40), np.uint8))
    np.testing.assert_allclose(dt, 50.0)
    assert (distance_transform(np.zeros((3, 4), bool), empty_value=7.0) == 7.0).all()


def test_edge_input_errors():
    with pytest.raises(ValueError, match="2-D"):
        silhouette_edges(np.zeros((3, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="bool or integer"):
        distance_transform(np.zeros((3, 4), np.float32))
