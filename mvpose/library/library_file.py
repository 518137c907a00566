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
(truncation), optionally the content hash (corruption), and that the library
was built for the expected body model and configuration.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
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
        return PoseGrid.from_arrays(arrays, json.loads(self.attrs["grid_meta"]))

    def exemplar_tree(self):
        """The exemplar tree (:class:`mvpose.library.exemplar_tree.ExemplarTree`) of the ``tree`` section."""
        from mvpose.library.exemplar_tree import ExemplarTree

        return ExemplarTree.from_arrays({k: np.asarray(v) for k, v in self.arrays("tree").items()})

    @classmethod
    def open(
        cls,
        path: str | Path,
        *,
        body_fingerprint: str | None = None,
        identity_fingerprint: str | None = None,
        verify: bool = False,
    ) -> LibraryFile:
        """Open and check a library file; raises LibraryError with the cause and the fix."""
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
                sections = {}
                for sec in f:
                    layout[sec] = {}
                    sections[sec] = {}
                    for name, ds in f[sec].items():
                        offset = ds.id.get_offset()
                        if offset is not None and offset + ds.dtype.itemsize * ds.size > size:
                            raise LibraryError(
                                f"{path} is truncated: {sec}/{name} ends past the end of the file; "
                                "rebuild it or copy it again"
                            )
                        layout[sec][name] = (offset, ds.dtype, ds.shape)
                        if verify:
                            sections[sec][name] = ds[()]
        except LibraryError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise LibraryError(f"{path} is not a readable library file (truncated or corrupt?): {exc}") from None
        expected = json.loads(attrs.get("sections", "{}"))
        found = {s: sorted(v) for s, v in layout.items()}
        if expected != found:
            raise LibraryError(f"{path} is incomplete: it should hold {expected}, it holds {found}; rebuild it")
        if verify and _content_hash(sections) != attrs.get("content_sha256"):
            raise LibraryError(f"{path} is corrupt: its arrays do not match their recorded hash; rebuild it")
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
