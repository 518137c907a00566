"""An interrupted library build resumes from its saved chunks and gives the uninterrupted library."""

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from mvpose.library.build import build_library, open_library
from mvpose.library.library_config import load_library_config

TINY = Path(__file__).resolve().parents[2] / "configs" / "library" / "tiny.toml"


class _Stop(KeyboardInterrupt):
    """Raised from the progress callback, like Ctrl-C in the middle of a phase."""


def _config():
    config = load_library_config(TINY)
    return dataclasses.replace(config, build=dataclasses.replace(config.build, chunk_size=1000, n_jobs=1))


def _interrupt_after(step: str, k: int, log: list):
    def progress(name, done, total):
        log.append((name, done, total))
        if name == step and done >= k and total > k:
            raise _Stop

    return progress


def _contents(path):
    lib = open_library(path, verify=True)
    arrays = {f"{s}/{k}": np.asarray(v).copy() for s in ("grid", "tree") for k, v in lib.arrays(s).items()}
    return arrays, lib.attrs["content_sha256"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "tiny.h5"
    log = []
    build_library(_config(), path, progress=lambda s, d, n: log.append((s, d, n)))
    return path, log


def test_progress_advances_per_chunk_in_every_phase(reference):
    path, log = reference
    steps = list(dict.fromkeys(s for s, _, _ in log))
    assert steps == [
        "pose grid",
        "coarse exemplars",
        "top tree",
        "assignment",
        "sub-trees",
        "leaf distance transforms",
        "writing",
    ]
    for s in steps:
        mine = [(d, n) for name, d, n in log if name == s]
        assert mine[0][0] == 0 and mine[-1][0] == mine[-1][1]  # starts at 0, ends at its total
        assert all(a[0] <= b[0] and a[1] == b[1] for a, b in itertools.pairwise(mine))
    n_assign = next(n for s, _, n in log if s == "assignment")
    assert n_assign == 5  # 4552 poses in chunks of 1000: the ETA moves per chunk
    assert not Path(str(path) + ".build").exists()  # the chunk store is removed once the file is written


@pytest.mark.parametrize(("step", "k"), [("assignment", 2), ("sub-trees", 1)])
def test_interrupted_build_resumes_to_the_same_library(reference, tmp_path, step, k):
    ref_path, _ = reference
    out = tmp_path / "tiny.h5"
    log = []
    with pytest.raises(_Stop):
        build_library(_config(), out, progress=_interrupt_after(step, k, log))
    assert not out.exists() and (tmp_path / "tiny.h5.build").is_dir()
    log2 = []
    build_library(_config(), out, progress=lambda s, d, n: log2.append((s, d, n)))
    first = {}
    for s, d, _ in log2:
        first.setdefault(s, d)
    assert first[step] == k  # finished chunks are reused, only the missing ones run
    assert first["top tree"] == 1  # the saved top tree is reused
    if step == "sub-trees":
        assert first["assignment"] == max(n for s, _, n in log2 if s == "assignment")
    a, h = _contents(out)
    b, h_ref = _contents(ref_path)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert h == h_ref
    assert not (tmp_path / "tiny.h5.build").exists()


def test_changed_configuration_does_not_reuse_chunks(tmp_path):
    out = tmp_path / "tiny.h5"
    with pytest.raises(_Stop):
        build_library(_config(), out, progress=_interrupt_after("assignment", 2, []))
    config = _config()
    other = dataclasses.replace(config, tree=dataclasses.replace(config.tree, seed=1))
    log = []
    with pytest.raises(_Stop):
        build_library(other, out, progress=_interrupt_after("assignment", 1, log))
    assert next(d for s, d, _ in log if s == "assignment") == 0  # another identity: started afresh
