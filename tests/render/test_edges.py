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
    np.testing.assert_allclose(dt, ref, atol=1e-3)
    assert (dt[edges > 0] == 0).all()


def test_distance_transform_without_edges_is_finite():
    dt = distance_transform(np.zeros((30, 40), np.uint8))
    np.testing.assert_allclose(dt, 50.0)
    assert (distance_transform(np.zeros((3, 4), bool), empty_value=7.0) == 7.0).all()


def test_edge_input_errors():
    with pytest.raises(ValueError, match="2-D"):
        silhouette_edges(np.zeros((3, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="bool or integer"):
        distance_transform(np.zeros((3, 4), np.float32))
