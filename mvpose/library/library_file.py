"""The library file: one HDF5 file holding everything ``estimate`` needs offline (docs/contracts.md).

Layout::

    /                 attrs: format, format_version, mvpose_version, created,
                             config (JSON), body (JSON), body_fingerprint,
                             identity_fingerprint, content_sha256, sections (JSON)
    /<section>/<name> one dataset per array: grid, tree, lookup, models, ...

Hot arrays are stored uncompressed and contiguous, so :class:`LibraryFile`
memory-maps them straight from the file (``np.memmap`` at the dataset's
offset); nothing is unpickled.  A file is written under a temporary name and
renamed when complete, so a crash never leaves a file that looks finished.
Opening checks the format, that no dataset runs past the end of the file
(truncation), the content hash (corruption), and that the library was built
for the expected body model and configuration.  The hash is computed from the
file's bytes in place (memory-mapped, no copy), once per file: a file found
intact is remembered by its path, size, modification time and inode in the
user's cache (``$MVPOSE_CACHE_DIR``, else ``$XDG_CACHE_HOME/mvpose`` or
``~/.cache/mvpose``), so later runs on a large library start at once.  The
tree's index arrays are checked for range before any use (a corrupt offset
must not become a huge allocation).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
from contextlib import suppress
from pathlib import Path
from typing import Any

import numpy as np

from mvpose import __version__
from mvpose.errors import LibraryError

FORMAT = "mvpose-library"
FORMAT_VERSION = 1


#: Attributes that :func:`write_library` writes itself; the others are a library's extra attributes.
CORE_ATTRS = frozenset(
    {"format", "format_version", "mvpose_version", "created", "config", "body", "body_fingerprint",
     "identity_fingerprint", "content_sha256", "sections"}
)  # fmt: skip


def extra_attributes(attrs: dict) -> dict:
    """A library's attributes beyond :data:`CORE_ATTRS`, decoded (JSON strings to values): to rewrite it."""
    out = {}
    for k, v in attrs.items():
        if k in CORE_ATTRS:
            continue
        try:
            out[k] = json.loads(v) if isinstance(v, str) else v
        except ValueError:
            out[k] = v
    return out


def fingerprint(obj: Any) -> str:
    """SHA-256 of a JSON-able object (sorted keys): the identity of a configuration."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def _content_hash(sections: dict[str, dict[str, np.ndarray]]) -> str:
    h = hashlib.sha256()
    for sec in sorted(sections):
        for name in sorted(sections[sec]):
            a = np.ascontiguousarray(sections[sec][name])
            h.update(f"{sec}/{name}:{a.dtype.str}:{a.shape}".encode())
            h.update(a.reshape(-1).view(np.uint8))  # the bytes in place: no copy of a large array
    return h.hexdigest()


#: Bytes hashed per step when a library is verified from its file.
_HASH_CHUNK = 64 << 20
#: Libraries remembered as verified (the oldest are dropped beyond this).
_VERIFIED_CACHE_SIZE = 256


def _cache_file() -> Path:
    root = os.environ.get("MVPOSE_CACHE_DIR")
    if root:
        return Path(root) / "verified_libraries.json"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "mvpose" / "verified_libraries.json"


def _file_key(path: Path) -> tuple[str, dict]:
    st = path.stat()
    return str(path.resolve()), {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "inode": st.st_ino}


def _read_verified() -> dict:
    try:
        data = json.loads(_cache_file().read_text(encoding="utf-8"))
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _known_intact(path: Path, content_sha256: str) -> bool:
    """Whether this very file (same path, size, mtime, inode) was found to hold ``content_sha256`` before."""
    try:
        key, stat = _file_key(path)
    except OSError:
        return False
    entry = _read_verified().get(key)
    return isinstance(entry, dict) and entry == {**stat, "content_sha256": content_sha256}


def _remember_intact(path: Path, content_sha256: str) -> None:
    """Record that ``path`` holds ``content_sha256`` (best effort: a read-only cache is no error)."""
    with suppress(OSError):
        key, stat = _file_key(path)
        data = _read_verified()
        data.pop(key, None)
        data[key] = {**stat, "content_sha256": content_sha256}
        data = dict(list(data.items())[-_VERIFIED_CACHE_SIZE:])
        cache = _cache_file()
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_name(f".{cache.name}.{os.getpid()}")
        tmp.write_text(json.dumps(data), encoding="utf-8")
        os.replace(tmp, cache)


def _file_content_hash(path: Path, f, layout: dict[str, dict[str, tuple]]) -> str:
    """:func:`_content_hash` of an open library's arrays, read in place from the file (chunks of a memory map)."""
    h = hashlib.sha256()
    for sec in sorted(layout):
        for name in sorted(layout[sec]):
            offset, dtype, shape = layout[sec][name]
            dtype = np.dtype(dtype)
            h.update(f"{sec}/{name}:{dtype.str}:{tuple(shape)}".encode())
            n_bytes = int(np.prod(shape)) * dtype.itemsize
            if n_bytes == 0:
                continue
            if offset is None:  # chunked or compressed: through HDF5
                h.update(np.ascontiguousarray(f[sec][name][()]).reshape(-1).view(np.uint8))
                continue
            raw = np.memmap(path, dtype=np.uint8, mode="r", offset=offset, shape=(n_bytes,))
            for i in range(0, n_bytes, _HASH_CHUNK):
                h.update(raw[i : i + _HASH_CHUNK])
            del raw
    return h.hexdigest()


def write_library(
    path: str | Path,
    sections: dict[str, dict[str, np.ndarray]],
    *,
    config: dict,
    body: dict,
    body_fingerprint: str,
    identity_fingerprint: str,
    extra_attrs: dict[str, Any] | None = None,
) -> Path:
    """Write a complete library file atomically; returns its path."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["mvpose_version"] = __version__
            f.attrs["created"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
            f.attrs["config"] = json.dumps(config, sort_keys=True)
            f.attrs["body"] = json.dumps(body, sort_keys=True)
            f.attrs["body_fingerprint"] = body_fingerprint
            f.attrs["identity_fingerprint"] = identity_fingerprint
            f.attrs["content_sha256"] = _content_hash(sections)
            f.attrs["sections"] = json.dumps({s: sorted(a) for s, a in sections.items()}, sort_keys=True)
            for key, value in (extra_attrs or {}).items():
                f.attrs[key] = json.dumps(value, sort_keys=True)
            for sec, arrays in sections.items():
                g = f.create_group(sec)
                for name, a in arrays.items():
                    # Contiguous, uncompressed: memory-mappable by offset.
                    g.create_dataset(name, data=np.ascontiguousarray(a))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def rewrite_library(lib: LibraryFile, sections: dict[str, dict[str, np.ndarray]], extra_attrs=None) -> Path:
    """Rewrite ``lib``'s file atomically with ``sections`` added or replacing its own; all else is kept.

    Every other section is copied into memory first (the file is replaced underneath its memory maps), and
    the attributes beyond :data:`CORE_ATTRS` are kept, updated by ``extra_attrs``.
    """
    attrs = dict(lib.attrs)
    out = {s: {n: np.array(a) for n, a in lib.arrays(s).items()} for s in lib.sections() if s not in sections}
    out.update(sections)
    extra = extra_attributes(attrs)
    extra.update(extra_attrs or {})
    return write_library(
        lib.path, out, config=lib.config, body=lib.body, body_fingerprint=attrs["body_fingerprint"],
        identity_fingerprint=attrs["identity_fingerprint"], extra_attrs=extra,
    )  # fmt: skip


def _monotone_offsets(a: np.ndarray, end: int) -> bool:
    """Whether ``a`` (1-D) starts at 0, never decreases and ends at ``end``."""
    a = np.asarray(a)
    return a.ndim == 1 and a.size >= 1 and int(a[0]) == 0 and int(a[-1]) == end and bool(np.all(np.diff(a) >= 0))


def _tree_problem(arrays: dict[str, np.ndarray]) -> str:
    """What is wrong with the tree's index arrays ('' when nothing): shapes, offsets and indices in range.

    Cheap (comparisons on the memory maps) and run before the arrays are used, so that a corrupt count or
    offset is an error, not an allocation of its size."""
    need = ("level_offsets", "parent", "first_child", "n_children", "contour_offsets", "contour_points",
            "leaf_offsets", "leaf_pose_ids", "leaf_of_pose")  # fmt: skip
    missing = [k for k in need if k not in arrays]
    if missing:
        return f"lacks the arrays {', '.join(missing)}"
    parent, first, count = arrays["parent"], arrays["first_child"], arrays["n_children"]
    n = int(parent.shape[0]) if parent.ndim == 1 else -1
    if n < 1 or first.shape != (n,) or count.shape != (n,):
        return "has parent / first_child / n_children arrays of different lengths"
    lo = arrays["level_offsets"]
    if not _monotone_offsets(lo, n):
        return "has level offsets that do not run from 0 to its node count"
    if (
        np.any(parent < -1)
        or np.any(parent >= n)
        or np.any(count < 0)
        or np.any(first < 0)
        or np.any(first + count > n)
    ):
        return "has parent or child indices outside its nodes"
    if (
        not _monotone_offsets(arrays["contour_offsets"], len(arrays["contour_points"]))
        or len(arrays["contour_offsets"]) != n + 1
    ):
        return "has contour offsets that do not match its contour points"
    n_leaves = int(lo[-1] - lo[-2]) if lo.size >= 2 else -1
    leaf_offsets, ids, of_pose = arrays["leaf_offsets"], arrays["leaf_pose_ids"], arrays["leaf_of_pose"]
    if len(leaf_offsets) != n_leaves + 1 or not _monotone_offsets(leaf_offsets, len(ids)):
        return "has leaf offsets that do not match its leaves and their poses"
    n_poses = len(of_pose)
    if len(ids) != n_poses or (n_poses and (int(ids.min()) < 0 or int(ids.max()) >= n_poses)):
        return "has leaf pose ids outside its poses"
    if n_poses and (int(of_pose.min()) < int(lo[-2]) or int(of_pose.max()) >= n):
        return "has poses assigned to nodes that are not leaves"
    return ""


class LibraryFile:
    """An opened library: provenance attributes and memory-mapped arrays.

    Use :meth:`open`; ``array(section, name)`` returns a read-only memory map
    (or an in-memory copy for an empty dataset).
    """

    def __init__(self, path: Path, attrs: dict[str, Any], layout: dict[str, dict[str, tuple]]):
        self.path = path
        self.attrs = attrs
        self._layout = layout  # section -> name -> (offset, dtype, shape)

    @property
    def config(self) -> dict:
        return json.loads(self.attrs["config"])

    @property
    def body(self) -> dict:
        return json.loads(self.attrs["body"])

    def sections(self) -> dict[str, list[str]]:
        return {s: sorted(v) for s, v in self._layout.items()}

    def has(self, section: str, name: str | None = None) -> bool:
        return section in self._layout and (name is None or name in self._layout[section])

    def array(self, section: str, name: str) -> np.ndarray:
        try:
            offset, dtype, shape = self._layout[section][name]
        except KeyError:
            have = ", ".join(f"{s}/{n}" for s, v in self._layout.items() for n in v)
            raise LibraryError(f"{self.path}: the library has no array {section}/{name} (it has: {have})") from None
        if offset is None or int(np.prod(shape)) == 0:
            import h5py

            with h5py.File(self.path, "r") as f:
                return np.asarray(f[section][name][()])
        return np.memmap(self.path, dtype=dtype, mode="r", offset=offset, shape=shape)

    def arrays(self, section: str) -> dict[str, np.ndarray]:
        if section not in self._layout:
            raise LibraryError(
                f"{self.path}: the library has no section '{section}' (it has: {', '.join(self._layout)})"
            )
        return {name: self.array(section, name) for name in self._layout[section]}

    def pose_grid(self):
        """The allowable poses H (:class:`mvpose.library.pose_grid.PoseGrid`) of the ``grid`` section."""
        from mvpose.library.pose_grid import PoseGrid

        arrays = {k: np.asarray(v) for k, v in self.arrays("grid").items()}
        try:
            return PoseGrid.from_arrays(arrays, json.loads(self.attrs["grid_meta"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise LibraryError(f"{self.path}: its pose grid is not readable ({exc}); rebuild the library") from None

    def exemplar_tree(self):
        """The exemplar tree (:class:`mvpose.library.exemplar_tree.ExemplarTree`) of the ``tree`` section."""
        from mvpose.library.exemplar_tree import ExemplarTree

        arrays = self.arrays("tree")
        problem = _tree_problem(arrays)
        if problem:
            raise LibraryError(f"{self.path} is corrupt: its exemplar tree {problem}; rebuild the library")
        try:
            return ExemplarTree.from_arrays({k: np.asarray(v) for k, v in arrays.items()})
        except (KeyError, TypeError, ValueError) as exc:
            raise LibraryError(f"{self.path}: its exemplar tree is not readable ({exc}); rebuild the library") from None

    @classmethod
    def open(
        cls,
        path: str | Path,
        *,
        body_fingerprint: str | None = None,
        identity_fingerprint: str | None = None,
        verify: bool | None = None,
    ) -> LibraryFile:
        """Open and check a library file; raises LibraryError with the cause and the fix.

        ``verify``: check the content hash always (True), never (False), or once per file (None: skipped when
        this file, unchanged, was found intact before; see the module docstring).  A file that records no
        hash (an older mvpose wrote it) is not checked.
        """
        import h5py

        path = Path(path)
        if not path.is_file():
            raise LibraryError(f"library file not found: {path}; build one with `mvpose build-library`")
        size = path.stat().st_size
        try:
            with h5py.File(path, "r") as f:
                attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
                if attrs.get("format") != FORMAT:
                    raise LibraryError(f"{path} is an HDF5 file but not an mvpose library (no format={FORMAT!r})")
                if int(attrs.get("format_version", -1)) != FORMAT_VERSION:
                    raise LibraryError(
                        f"{path}: library format version {attrs.get('format_version')} is not supported by mvpose "
                        f"{__version__} (expects {FORMAT_VERSION}); rebuild it with `mvpose build-library`"
                    )
                layout: dict[str, dict[str, tuple]] = {}
                for sec in f:
                    layout[sec] = {}
                    for name, ds in f[sec].items():
                        offset = ds.id.get_offset()
                        if offset is not None and offset + ds.dtype.itemsize * ds.size > size:
                            raise LibraryError(
                                f"{path} is truncated: {sec}/{name} ends past the end of the file; "
                                "rebuild it or copy it again"
                            )
                        layout[sec][name] = (offset, ds.dtype, ds.shape)
                try:
                    expected = json.loads(attrs.get("sections", "{}"))
                except ValueError:
                    raise LibraryError(f"{path} is corrupt: its list of sections is not readable; rebuild it") from None
                found = {s: sorted(v) for s, v in layout.items()}
                if expected != found:
                    raise LibraryError(f"{path} is incomplete: it should hold {expected}, it holds {found}; rebuild it")
                recorded = attrs.get("content_sha256")
                check = recorded is not None and verify is not False
                if check and (verify or not _known_intact(path, recorded)):
                    if _file_content_hash(path, f, layout) != recorded:
                        raise LibraryError(
                            f"{path} is corrupt: its arrays do not match their recorded hash (a damaged copy or "
                            "disk); copy it again or rebuild it with `mvpose build-library`"
                        )
                    _remember_intact(path, recorded)
        except LibraryError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise LibraryError(f"{path} is not a readable library file (truncated or corrupt?): {exc}") from None
        for key in ("config", "body"):
            try:
                json.loads(attrs.get(key, "{}"))
            except (TypeError, ValueError):
                raise LibraryError(f"{path} is corrupt: its attribute {key!r} is not readable; rebuild it") from None
        lib = cls(path, attrs, layout)
        if body_fingerprint is not None and attrs.get("body_fingerprint") != body_fingerprint:
            name = lib.body.get("name", "?")
            raise LibraryError(
                f"{path} was built for another body model ({name!r}, fingerprint "
                f"{str(attrs.get('body_fingerprint'))[:12]}…) than the one in use "
                f"({body_fingerprint[:12]}…); rebuild the library with this body or pass the body it was built for"
            )
        if identity_fingerprint is not None and attrs.get("identity_fingerprint") != identity_fingerprint:
            raise LibraryError(
                f"{path} was built with another pose grid / exemplar / tree configuration than requested; "
                "rebuild it with `mvpose build-library --config ...` or use the configuration it records"
            )
        return lib
