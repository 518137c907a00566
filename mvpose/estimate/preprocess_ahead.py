"""Decoding and pre-processing (§3.3) one frame ahead, on a thread of its own, while the cascade runs.

Pre-processing a frame depends on the frames before it only through the pre-processor's own state (the
background models, the tracking prior and the protected regions), never on the poses that the cascade
finds.  So frame t + 1 can be decoded and pre-processed while frame t goes through §3.4–3.8: the
features are the same as when the two alternate, and the stages that use fewer than all cores (the numpy
work between kernels, three cameras on two threads) leave room for it.  Measured on platform-12
(balanced preset, 2 cores): see docs/estimate_speed.md.

Pre-processing launches no parallel (``prange``) numba kernel, so it never competes with the cascade's
for numba's thread pool; it keeps that property as long as :mod:`mvpose.preprocess` does.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any


class PreprocessAhead:
    """Iterate ``(frame, images, preprocessed)`` over ``frames`` with the next frame prepared in advance.

    ``frames`` : an iterable of ``(frame, images)`` (a sequence's decoder); it is only advanced on the
    helper thread, one frame at a time.  ``preprocess(frame, images)`` runs for the frames that ``wanted``
    accepts (in frame order, each once) and its result comes with the frame; other frames come with None.
    With ``ahead`` False everything runs on the calling thread when the frame is asked for (one core).
    Use as a context manager: leaving it waits for the frame in flight (so the decoder is idle before the
    sequence is closed) and drops it.  An error while decoding or pre-processing a frame is raised when
    that frame is asked for, after every earlier frame has been handed out.
    """

    def __init__(
        self,
        frames: Iterable[tuple[int, Any]],
        preprocess: Callable[[int, Any], Any],
        wanted: Callable[[int], bool],
        *,
        ahead: bool = True,
    ):
        self._frames = iter(frames)
        self._preprocess = preprocess
        self._wanted = wanted
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mvpose-preprocess") if ahead else None
        self._next: Future | None = None

    def _step(self):
        try:
            frame, images = next(self._frames)
        except StopIteration:
            return None
        return frame, images, self._preprocess(frame, images) if self._wanted(frame) else None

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

    def __enter__(self) -> PreprocessAhead:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
