"""Resumable chunked work for long builds: each finished chunk is saved at once and reused on a rerun.

A build splits its expensive steps (collision filtering, exemplar rendering
and assignment, sub-tree construction) into chunks.  Each chunk's result (a
dict of numpy arrays) is written to ``<store>/<step>/<index>.npz`` as soon as
it finishes (atomically: written under a temporary name, then renamed), so an
interrupted build keeps what it finished and a rerun with the same
configuration redoes only the missing chunks.  The store is keyed by the
content hash of the configuration, so a changed configuration never reuses
stale chunks.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from mvpose.errors import MvposeError


class ChunkStore:
    """Chunks of one build, in ``root`` (created), for the configuration with hash ``key``."""

    def __init__(self, root: str | Path, key: str):
        self.root = Path(root)
        self.key = key
        stamp = self.root / "build.json"
        if stamp.exists():
            try:
                old = json.loads(stamp.read_text()).get("key")
            except (OSError, ValueError):
                old = None
            if old != key:  # another configuration's leftovers: start afresh
                shutil.rmtree(self.root)
        self.root.mkdir(parents=True, exist_ok=True)
        stamp.write_text(json.dumps({"key": key}))

    def _path(self, step: str, index: int) -> Path:
        return self.root / step / f"{index:06d}.npz"

    def has(self, step: str, index: int) -> bool:
        return self._path(step, index).is_file()

    def save(self, step: str, index: int, arrays: dict[str, np.ndarray]) -> None:
        path = self._path(step, index)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    def load(self, step: str, index: int) -> dict[str, np.ndarray]:
        path = self._path(step, index)
        try:
            with np.load(path) as data:
                return {k: data[k] for k in data.files}
        except (OSError, ValueError) as exc:
            raise MvposeError(f"build chunk {path} is unreadable ({exc}); delete it and rerun to rebuild it") from None

    def run(
        self,
        step: str,
        n_chunks: int,
        work: Callable[[int], dict[str, np.ndarray]],
        n_jobs: int = 1,
        progress: Callable[[str, int, int], None] | None = None,
    ) -> list[dict[str, np.ndarray]]:
        """Results of ``work(i)`` for i < n_chunks, computing only the chunks not saved yet.

        With ``n_jobs`` > 1 the missing chunks run in joblib threads (the heavy
        work happens in nogil numba kernels); each is saved as it finishes.
        """
        todo = [i for i in range(n_chunks) if not self.has(step, i)]
        done = n_chunks - len(todo)
        if progress is not None:
            progress(step, done, n_chunks)

        def one(i: int) -> int:
            self.save(step, i, work(i))
            return i

        if n_jobs == 1 or len(todo) <= 1:
            results: Iterable[int] = (one(i) for i in todo)
        else:
            from joblib import Parallel, delayed

            results = Parallel(n_jobs=n_jobs, backend="threading", return_as="generator_unordered")(
                delayed(one)(i) for i in todo
            )
        for _ in results:
            done += 1
            if progress is not None:
                progress(step, done, n_chunks)
        return [self.load(step, i) for i in range(n_chunks)]

    def remove(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)
