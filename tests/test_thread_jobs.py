"""Tests of mvpose.thread_jobs: chunks cover every candidate once; threaded runs equal serial ones."""

import threading

import numpy as np
import pytest

from mvpose.thread_jobs import (
    ChunkPool,
    ThreadMap,
    camera_chunks,
    chunk_bounds,
    imap_in_threads,
    map_in_threads,
    run_jobs,
)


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


@pytest.mark.parametrize("n_threads", [1, 3])
def test_map_in_threads_keeps_the_order_and_runs_serially_on_one_thread(n_threads):
    where = []

    def slow_square(x):
        where.append(threading.get_ident())
        return x * x

    items = range(20)
    assert map_in_threads(slow_square, items, n_threads) == [x * x for x in items]
    assert (set(where) == {threading.get_ident()}) == (n_threads == 1)
    assert map_in_threads(slow_square, [], n_threads) == []
    assert map_in_threads(slow_square, [4], n_threads) == [16]


def test_imap_in_threads_yields_in_order_as_results_come():
    seen = []
    for n_threads in (1, 4):
        got = imap_in_threads(lambda x: -x, range(7), n_threads)
        seen.append(next(got))  # the first result before the rest are asked for
        seen.extend(got)
    assert seen == [-x for x in range(7)] * 2


def test_thread_map_keeps_one_pool_across_calls():
    pool = ThreadMap()
    assert pool.map(lambda x: x + 1, [1], 4) == [2] and pool._pool is None  # one item: on this thread
    first = pool.map(lambda x: (x, threading.get_ident()), range(6), 2)
    kept = pool._pool
    second = pool.map(lambda x: (x, threading.get_ident()), range(6), 2)
    assert pool._pool is kept and [x for x, _ in first] == [x for x, _ in second] == list(range(6))
    assert threading.get_ident() not in {t for _, t in first + second}
    pool.close()
    assert pool._pool is None
