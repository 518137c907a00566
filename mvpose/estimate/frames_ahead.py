"""The frame-local stages of the next frames on threads of their own, while this frame finishes.

Decoding, pre-processing (§3.3) and the detections (§3.4.3–3.6.1) of a frame depend on the frames before
it only through the pre-processor's own state (background models, tracking prior, protected regions) and
the leaf-DT cache, never on the poses that rendering verification, the optimisation and the temporal
stages find for earlier frames.  And the detections of a frame need only its own pre-processing.  So
while frame t goes through §3.6.2–3.8, frame t + 1 is detected on one thread and frame t + 2 decoded and
pre-processed on another: every result is the same as when they alternate, and the three stages fill each
other's idle cores (the numpy work between kernels, three cameras on two threads, a stage waiting for
the one before).  Measured on platform-12 (2 cores): see docs/estimate_speed.md.

The detections and the later stages launch parallel (``prange``) numba kernels.  numba's ``omp`` and
``tbb`` threading layers accept launches from several threads at once; its ``workqueue`` fallback (where
neither OpenMP nor TBB is installed) terminates the process on such a launch, so there only the
pre-processing, which launches no parallel kernel, runs ahead, one frame (:func:`parallel_kernels_threadsafe`).
"""

from __future__ import annotations

from collections import deque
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
    """Iterate ``(frame, images, prepared)`` over ``frames`` with the next frames prepared in advance.

    ``frames`` : an iterable of ``(frame, images)`` (a sequence's decoder); it is only advanced on the
    helper thread, one frame at a time.  ``prepare(frame, images)`` runs for the frames that ``wanted``
    accepts (in frame order, each once) and its result comes with the frame; other frames come with None.
    ``then(frame, prepared)`` : an optional second stage, on a thread of its own, whose result replaces
    ``prepared``: while the caller works on frame t, ``then`` runs on frame t + 1 and ``prepare`` on frame
    t + 2 (each stage sees the frames in order, each once, so each may keep state across frames).
    With ``ahead`` False everything runs on the calling thread when the frame is asked for (one core).
    Use as a context manager: leaving it waits for the frames in flight (so the decoder is idle before the
    sequence is closed) and drops them.  An error while decoding or preparing a frame is raised when
    that frame is asked for, after every earlier frame has been handed out.
    """

    def __init__(
        self,
        frames: Iterable[tuple[int, Any]],
        prepare: Callable[[int, Any], Any],
        wanted: Callable[[int], bool],
        *,
        then: Callable[[int, Any], Any] | None = None,
        ahead: bool = True,
    ):
        self._frames = iter(frames)
        self._prepare = prepare
        self._then = then
        self._wanted = wanted
        n_pools = (1 if then is None else 2) if ahead else 0
        self._pools = [
            ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"mvpose-ahead-{k}") for k in range(n_pools)
        ]
        self._queue: deque[Future] = deque()

    def _first(self):
        try:
            frame, images = next(self._frames)
        except StopIteration:
            return None
        return frame, images, self._prepare(frame, images) if self._wanted(frame) else None

    def _second(self, item):
        if item is None or item[2] is None or self._then is None:
            return item
        frame, images, prepared = item
        return frame, images, self._then(frame, prepared)

    def _submit(self) -> None:
        future = self._pools[0].submit(self._first)
        if len(self._pools) > 1:
            # The second stage's thread waits for the first stage's result of the same frame; it takes the
            # frames in submission order, so in frame order.
            future = self._pools[1].submit(lambda first=future: self._second(first.result()))
        self._queue.append(future)

    def __iter__(self) -> Iterator[tuple[int, Any, Any]]:
        if not self._pools:
            while (item := self._second(self._first())) is not None:
                yield item
            return
        while len(self._queue) < len(self._pools):
            self._submit()
        while True:
            item = self._queue.popleft().result()
            if item is None:
                return
            self._submit()
            yield item

    def close(self) -> None:
        # The first stage's queued frames are cancelled before waiting for the second stage, whose running
        # task may wait for one of them (it then ends with CancelledError, which nobody asks for).
        for pool in self._pools:
            pool.shutdown(wait=False, cancel_futures=True)
        for pool in reversed(self._pools):
            pool.shutdown(wait=True)
        self._pools = []
        self._queue.clear()

    def __enter__(self) -> FramesAhead:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
