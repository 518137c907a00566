"""The frame-local stages of the next frame on a thread of their own, while this frame finishes.

Decoding, pre-processing (§3.3) and the detections (§3.4.3–3.6.1) of a frame depend on the frames before
it only through the pre-processor's own state (background models, tracking prior, protected regions) and
the leaf-DT cache, never on the poses that rendering verification, the optimisation and the temporal
stages find for earlier frames.  So frame t + 1 is decoded, pre-processed and detected while frame t goes
through §3.6.2–3.8: every result is the same as when they alternate, and the two halves fill each other's
idle cores (the numpy work between kernels, three cameras on two threads).  Measured on platform-12
(2 cores): see docs/estimate_speed.md.

Both halves launch parallel (``prange``) numba kernels.  numba's ``omp`` and ``tbb`` threading layers
accept launches from several threads at once; its ``workqueue`` fallback (where neither OpenMP nor TBB is
installed) terminates the process on such a launch, so there only the pre-processing, which launches no
parallel kernel, runs ahead (:func:`parallel_kernels_threadsafe`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any


def parallel_kernels_threadsafe() -> bool:
    """Whether numba's threading layer takes parallel kernels launched from several threads at once (``omp``,
    ``tbb``; not ``workqueue``).  Loads the layer first (one tiny parallel kernel)."""
    import numba

    from mvpose.estimate._threading_kernels import load_threading_layer

    load_threading_layer(4)
    return numba.threading_layer() in ("omp", "tbb")


class FramesAhead:
    """Iterate ``(frame, images, prepared)`` over ``frames`` with the next frame prepared in advance.

    ``frames`` : an iterable of ``(frame, images)`` (a sequence's decoder); it is only advanced on the
    helper thread, one frame at a time.  ``prepare(frame, images)`` runs for the frames that ``wanted``
    accepts (in frame order, each once) and its result comes with the frame; other frames come with None.
    With ``ahead`` False everything runs on the calling thread when the frame is asked for (one core).
    Use as a context manager: leaving it waits for the frame in flight (so the decoder is idle before the
    sequence is closed) and drops it.  An error while decoding or preparing a frame is raised when
    that frame is asked for, after every earlier frame has been handed out.
    """

    def __init__(
        self,
        frames: Iterable[tuple[int, Any]],
        prepare: Callable[[int, Any], Any],
        wanted: Callable[[int], bool],
        *,
        ahead: bool = True,
    ):
        self._frames = iter(frames)
        self._prepare = prepare
        self._wanted = wanted
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mvpose-ahead") if ahead else None
        self._next: Future | None = None

    def _step(self):
        try:
            frame, images = next(self._frames)
        except StopIteration:
            return None
        return frame, images, self._prepare(frame, images) if self._wanted(frame) else None

    def __iter__(self) -> Iterator[tuple[int, Any, Any]]:
        if self._pool is None:
            while (item := self._step()) is not None:
                yield item
            return
        if self._next is None:
            self._next = self._pool.submit(self._step)
        while True:
            item = self._next.result()
            if item is None:
                return
            self._next = self._pool.submit(self._step)
            yield item

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> FramesAhead:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
