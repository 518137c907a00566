"""Tests of mvpose.thread_jobs: chunks cover every candidate once; threaded runs equal serial ones."""

import threading

import numpy as np
import pytest

from mvpose.thread_jobs import ChunkPool, camera_chunks, chunk_bounds, run_jobs


@pytest.mark.parametrize(("n", "k"), [(0, 3), (1, 4), (10, 3), (1000, 7), (5, 5), (7, 1)])
def test_chunk_bounds_cover_the_range_once(n, k):
    b = chunk_bounds(n, k)
    covered = [i for a, z in b for i in range(a, z)]
    assert covered == list(range(n))
    assert len(b) <= max(1, k) and all(z > a for a, z in b)
    if b:
        sizes = [z - a for a, z in b]
        assert max(sizes) - min(sizes) <= 1


def test_camera_chunks_split_each_camera_for_the_threads():
    assert camera_chunks([100, 0, 50], 1) == [(0, 0, 100), (2, 0, 50)]
    jobs = camera_chunks([1000, 0, 300], 2, min_chunk=200)
    assert jobs == [(0, 0, 500), (0, 500, 1000), (2, 0, 300)]  # 300 < 2 × 200: one chunk


def test_run_jobs_and_chunk_pool_equal_the_serial_result():
    rng = np.random.default_rng(0)
    x = rng.random(200_003)
    want = np.sqrt(x) * 3.0
    out = np.empty_like(x)

    def part(a, b):
        out[a:b] = np.sqrt(x[a:b]) * 3.0

    with ChunkPool(3, min_chunk=1000) as pool:
        seen = []
        lock = threading.Lock()

        def spy(a, b):
            with lock:
                seen.append((a, b))
            part(a, b)

        pool.run(spy, x.size)
        pool.run(part, 10)  # short: one call on this thread
    np.testing.assert_array_equal(out, want)
    assert sorted(seen) == chunk_bounds(x.size, 3)
    assert run_jobs(lambda a, b: a * b, [(1, 2), (3, 4), (5, 6)], 2) == [2, 12, 30]
    assert run_jobs(lambda a: -a, [(1,)], 4) == [-1]
