"""The two-pass plates' kernels (``clip_background.masked_median``, ``moved``) against numpy."""

import numpy as np
import pytest

from mvpose.preprocess.clip_background import masked_median


def _sorted_reference(samples, valid):
    """The lower middle of the valid samples by a full sort; the plain np.median where none is valid."""
    s = samples.astype(np.int16)
    s[~valid] = 32767  # invalid samples sort last
    s.sort(axis=0)
    count = valid.sum(axis=0)
    k = np.maximum(count - 1, 0) // 2
    med = np.take_along_axis(s, np.broadcast_to(k[None, :, :, None], (1, *s.shape[1:])), axis=0)[0].astype(np.uint8)
    plain = np.median(samples, axis=0).astype(np.uint8)
    med[count == 0] = plain[count == 0]
    return med, count


@pytest.mark.parametrize("n_samples", [1, 2, 3, 4, 17, 40])
def test_masked_median_equals_the_sorted_stack(n_samples):
    rng = np.random.default_rng(n_samples)
    # Near-constant video-like pixels (many ties) beside uniformly random ones.
    base = rng.integers(0, 256, (1, 24, 31, 3))
    samples = np.clip(base + rng.integers(-3, 4, (n_samples, 24, 31, 3)), 0, 255).astype(np.uint8)
    samples[:, :, 15:] = rng.integers(0, 256, (n_samples, 24, 16, 3))
    valid = rng.random((n_samples, 24, 31)) < 0.6
    valid[:, :4] = False  # rows without a valid sample: the plain median
    valid[:, 4:8] = True
    med, count = masked_median(samples, valid)
    want, want_count = _sorted_reference(samples, valid)
    np.testing.assert_array_equal(count, want_count)
    np.testing.assert_array_equal(med, want)
    assert med.dtype == np.uint8 and med.shape == (24, 31, 3)


def test_masked_median_checks_shapes():
    with pytest.raises(ValueError, match="valid"):
        masked_median(np.zeros((3, 4, 5, 3), np.uint8), np.ones((3, 4, 4), bool))


@pytest.mark.parametrize("threshold", [25.0, 24.5, 0.0, 300.0])
def test_moved_pixels_equal_numpys_int16_difference(threshold):
    from mvpose.preprocess.clip_background import moved

    rng = np.random.default_rng(4)
    samples = rng.integers(0, 256, (7, 9, 11, 3), dtype=np.uint8)
    plate = rng.integers(0, 256, (9, 11, 3), dtype=np.uint8)
    samples[2] = np.clip(plate.astype(np.int16) + 25, 0, 255)  # exactly at the threshold
    want = np.abs(samples.astype(np.int16) - plate[None]).max(axis=-1) >= threshold
    got = moved(samples, plate, threshold)
    np.testing.assert_array_equal(got, want)
    assert got.dtype == bool and (0 < want.mean() < 1 or threshold in (0.0, 300.0))
    with pytest.raises(ValueError, match="plate"):
        moved(samples, plate[:-1], threshold)
