from pathlib import Path

import h5py
import numpy as np
import pytest

from mvpose.errors import LibraryError
from mvpose.library.library_file import LibraryFile, fingerprint, write_library


@pytest.fixture
def lib_path(tmp_path):
    rng = np.random.default_rng(0)
    sections = {
        "grid": {"codes": rng.integers(0, 60000, size=(1000, 3)).astype(np.uint16)},
        "tree": {"points": rng.normal(size=(500, 2)).astype(np.float32), "empty": np.zeros((0, 2), np.int16)},
    }
    path = write_library(
        tmp_path / "lib.h5",
        sections,
        config={"a": 1},
        body={"name": "b"},
        body_fingerprint="f" * 64,
        identity_fingerprint=fingerprint({"a": 1}),
    )
    return path, sections


def test_memory_mapped_read_returns_what_was_written(lib_path):
    path, sections = lib_path
    lib = LibraryFile.open(path, body_fingerprint="f" * 64, identity_fingerprint=fingerprint({"a": 1}), verify=True)
    codes = lib.array("grid", "codes")
    assert isinstance(codes, np.memmap)
    np.testing.assert_array_equal(codes, sections["grid"]["codes"])
    np.testing.assert_array_equal(lib.array("tree", "points"), sections["tree"]["points"])
    assert lib.array("tree", "empty").shape == (0, 2)
    assert lib.config == {"a": 1} and lib.sections() == {"grid": ["codes"], "tree": ["empty", "points"]}
    with pytest.raises(LibraryError, match="no array tree/nope"):
        lib.array("tree", "nope")


def test_another_body_or_configuration_is_refused(lib_path):
    path, _ = lib_path
    with pytest.raises(LibraryError, match="built for another body model"):
        LibraryFile.open(path, body_fingerprint="0" * 64)
    with pytest.raises(LibraryError, match="another pose grid"):
        LibraryFile.open(path, identity_fingerprint=fingerprint({"a": 2}))


def test_truncated_file_is_refused(lib_path, tmp_path):
    path, _ = lib_path
    cut = tmp_path / "cut.h5"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) - 2000])
    with pytest.raises(LibraryError, match="truncated"):
        LibraryFile.open(cut)


def test_corrupt_arrays_are_found_by_verification(lib_path):
    path, _ = lib_path
    with h5py.File(path, "r+") as f:
        f["grid"]["codes"][0, 0] += 1
    LibraryFile.open(path, verify=False)  # structure intact: opens unchecked
    with pytest.raises(LibraryError, match="corrupt"):
        LibraryFile.open(path, verify=True)
    with pytest.raises(LibraryError, match="do not match their recorded hash"):
        LibraryFile.open(path)  # the default checks a file it has not seen intact


def test_not_a_library(tmp_path):
    other = tmp_path / "x.h5"
    with h5py.File(other, "w") as f:
        f["a"] = np.zeros(3)
    with pytest.raises(LibraryError, match="not an mvpose library"):
        LibraryFile.open(other)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    with pytest.raises(LibraryError, match="not a readable library file"):
        LibraryFile.open(junk)
    with pytest.raises(LibraryError, match="not found"):
        LibraryFile.open(tmp_path / "missing.h5")


def _flip_bytes(path, section, name, where=0.5, n=16):
    """Corrupt ``n`` bytes of a dataset in place, as a damaged disk or copy would (no HDF5 call)."""
    with h5py.File(path, "r") as f:
        ds = f[section][name]
        offset, size = ds.id.get_offset(), ds.dtype.itemsize * ds.size
    at = offset + int(where * (size - n))
    data = bytearray(path.read_bytes())
    data[at : at + n] = bytes(255 - b for b in data[at : at + n])
    path.write_bytes(bytes(data))


def test_a_corrupt_library_is_refused_on_open_and_an_intact_one_hashed_once(tiny_library_path, tmp_path, monkeypatch):
    import shutil

    import mvpose.library.library_file as library_file
    from mvpose.library.build import open_library

    monkeypatch.setenv("MVPOSE_CACHE_DIR", str(tmp_path / "cache"))
    calls = []
    real = library_file._file_content_hash
    monkeypatch.setattr(library_file, "_file_content_hash", lambda *a: calls.append(1) or real(*a))
    lib = shutil.copy(tiny_library_path, tmp_path / "tiny.h5")
    open_library(lib)
    open_library(lib)  # the same file, unchanged: remembered as intact
    assert len(calls) == 1
    open_library(lib, verify=True)  # verify=True always hashes
    assert len(calls) == 2
    # Flipped bytes in the leaf DTs (the issue's case: accepted silently before): the file changed, so it is
    # hashed again, and refused.
    _flip_bytes(Path(lib), "leaf_dts", "dts")
    with pytest.raises(LibraryError, match="corrupt: its arrays do not match their recorded hash"):
        open_library(lib)


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("level_offsets", 10**12, "level offsets"),
        ("leaf_offsets", 10**12, "leaf offsets"),
        ("first_child", 10**12, "child indices"),
        ("leaf_of_pose", -5, "not leaves"),
    ],
)
def test_a_corrupt_tree_is_an_error_before_any_allocation(tiny_library_path, tmp_path, name, value, match):
    import shutil

    from mvpose.library.build import open_library

    lib = Path(shutil.copy(tiny_library_path, tmp_path / "tiny.h5"))
    with h5py.File(lib, "r+") as f:  # the write changes the content hash too: opened unchecked below
        a = f["tree"][name]
        a[len(a) // 2] = value
    opened = open_library(lib, verify=False)
    with pytest.raises(LibraryError, match=f"exemplar tree has .*{match}"):
        opened.exemplar_tree()
