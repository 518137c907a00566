import numpy as np
import pytest

from mvpose.errors import MvposeError
from mvpose.library.chunk_store import ChunkStore


def test_finished_chunks_are_not_redone(tmp_path):
    calls = []

    def work(i):
        calls.append(i)
        if i == 2 and len(calls) <= 3:
            raise KeyboardInterrupt  # an interrupted build
        return {"x": np.arange(i + 1)}

    store = ChunkStore(tmp_path / "s", "key-1")
    with pytest.raises(KeyboardInterrupt):
        store.run("step", 4, work)
    assert calls == [0, 1, 2]
    seen = []
    out = ChunkStore(tmp_path / "s", "key-1").run("step", 4, work, progress=lambda s, d, n: seen.append(d))
    assert calls == [0, 1, 2, 2, 3]  # only the missing chunks ran
    assert [len(r["x"]) for r in out] == [1, 2, 3, 4]
    assert seen[0] == 2 and seen[-1] == 4


def test_parallel_threads_give_the_same_results(tmp_path):
    out = ChunkStore(tmp_path, "k").run("s", 6, lambda i: {"v": np.full(3, i)}, n_jobs=2)
    assert [int(r["v"][0]) for r in out] == list(range(6))


def test_another_configuration_starts_afresh(tmp_path):
    ChunkStore(tmp_path / "s", "a").save("step", 0, {"x": np.zeros(1)})
    assert not ChunkStore(tmp_path / "s", "b").has("step", 0)


def test_unreadable_chunk_is_a_clear_error(tmp_path):
    store = ChunkStore(tmp_path, "k")
    store.save("s", 0, {"x": np.zeros(2)})
    (tmp_path / "s" / "000000.npz").write_bytes(b"garbage")
    with pytest.raises(MvposeError, match="delete it and rerun"):
        store.load("s", 0)
