"""Work mapped onto threads: per-camera jobs, and cameras × chunks of candidates balanced over the cores.

The one module that maps work onto a thread pool: any independent items (:func:`map_in_threads`, and
:func:`imap_in_threads` for results as they come, in order), the pre-processing's cameras
(:func:`map_cameras`, :class:`ThreadMap` for a pool kept across frames) and the cascade's jobs and chunks
(:func:`run_jobs`, :class:`ChunkPool`).  Threads pay off because the work releases the GIL (numba kernels,
OpenCV, numpy's sorts and medians); every function returns what the serial loop would.

Running one job per camera leaves cores idle whenever the number of cameras is not a multiple of the
number of threads (3 cameras on 2 threads: one thread does two cameras while the other waits).  Each
camera's candidates are therefore cut into contiguous chunks and every (camera, chunk) pair becomes a
job; the numba kernels release the GIL, so the jobs run side by side.  A job computes its candidates
exactly as a whole-camera call would (the kernels treat candidates independently), so results do not
depend on the number of threads.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from itertools import pairwise


def chunk_bounds(n_items: int, n_chunks: int) -> list[tuple[int, int]]:
    """At most ``n_chunks`` contiguous, nearly equal, non-empty ranges (start, stop) covering 0 … n_items."""
    n_items = int(n_items)
    n_chunks = max(1, min(int(n_chunks), n_items))
    if n_items <= 0:
        return []
    edges = [n_items * i // n_chunks for i in range(n_chunks + 1)]
    return [(a, b) for a, b in pairwise(edges) if b > a]


def camera_chunks(sizes: Sequence[int], n_threads: int, min_chunk: int = 64) -> list[tuple[int, int, int]]:
    """Jobs (camera, start, stop) over the cameras' candidate counts ``sizes``.

    With one thread every camera is one job.  Otherwise each camera is cut into about ``n_threads``
    chunks of at least ``min_chunk`` candidates, enough jobs for the threads to finish together.
    """
    jobs = []
    for c, n in enumerate(sizes):
        n = int(n)
        if n <= 0:
            continue
        parts = 1 if int(n_threads) <= 1 else max(1, min(int(n_threads), n // max(1, int(min_chunk))))
        jobs.extend((c, a, b) for a, b in chunk_bounds(n, parts))
    return jobs


def imap_in_threads(fn: Callable, items: Iterable, n_threads: int) -> Iterator:
    """``fn(x)`` for each of ``items``, yielded in the items' order as each is ready, on up to ``n_threads`` threads.

    Every item is handed to the pool at the first ``next``; with one thread (or one item) each runs on the
    calling thread when it is asked for.  For independent work (the same results on any number of
    threads) that spends its time where the GIL is released; the caller may act on each result in order
    (report progress) without a lock.
    """
    items = list(items)
    if int(n_threads) <= 1 or len(items) <= 1:
        for x in items:
            yield fn(x)
        return
    with ThreadPoolExecutor(max_workers=min(int(n_threads), len(items))) as pool:
        yield from pool.map(fn, items)


def map_in_threads(fn: Callable, items: Iterable, n_threads: int) -> list:
    """``[fn(x) for x in items]``, on up to ``n_threads`` threads (serially for one thread or one item)."""
    return list(imap_in_threads(fn, items, n_threads))


class ThreadMap:
    """:func:`map_in_threads` on a pool kept from one call to the next (one per frame: no pool made per frame).

    The pool is made at the first call that runs on threads, with ``min(n_threads, len(items))`` workers;
    a call with one thread or one item runs on the calling thread.  :meth:`close` ends its threads.
    """

    def __init__(self) -> None:
        self._pool: ThreadPoolExecutor | None = None

    def map(self, fn: Callable, items: Iterable, n_threads: int) -> list:
        """``[fn(x) for x in items]``, in order, on up to ``n_threads`` threads of the kept pool."""
        items = list(items)
        if int(n_threads) <= 1 or len(items) <= 1:
            return [fn(x) for x in items]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=min(int(n_threads), len(items)))
        return list(self._pool.map(fn, items))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


def map_cameras(fn, n_cameras: int, n_threads: int) -> list:
    """``[fn(c) for c in range(n_cameras)]``, on up to ``n_threads`` threads.

    For per-camera work that is independent (the same results on any number of threads) and spends its
    time where the GIL is released (OpenCV, numpy's medians, numba kernels).
    """
    return map_in_threads(fn, range(n_cameras), n_threads)


def run_jobs(fn: Callable, jobs: Sequence, n_threads: int) -> list:
    """``[fn(*job) for job in jobs]``, on up to ``n_threads`` threads when there is more than one job."""
    return map_in_threads(lambda job: fn(*job), jobs, n_threads)


class ChunkPool:
    """A pool of ``n_threads`` threads that runs ``fn(start, stop)`` over the chunks of long index ranges.

    Callers on several threads may share it (the per-camera traversals of the matching); a range shorter
    than ``min_chunk`` per thread runs on the calling thread.  Use as a context manager.
    """

    def __init__(self, n_threads: int, min_chunk: int = 50_000):
        self.n_threads = max(1, int(n_threads))
        self.min_chunk = max(1, int(min_chunk))
        self._pool = ThreadPoolExecutor(max_workers=self.n_threads) if self.n_threads > 1 else None

    def run(self, fn: Callable[[int, int], None], n_items: int) -> None:
        """``fn(a, b)`` over chunks (a, b) covering 0 … n_items, side by side; returns when all are done."""
        parts = min(self.n_threads, int(n_items) // self.min_chunk)
        if self._pool is None or parts <= 1:
            if n_items > 0:
                fn(0, int(n_items))
            return
        for f in [self._pool.submit(fn, a, b) for a, b in chunk_bounds(n_items, parts)]:
            f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()

    def __enter__(self) -> ChunkPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
