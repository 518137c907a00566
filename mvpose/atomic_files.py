"""Files written whole or not at all: a temporary name beside the target, renamed into place when complete.

A crash, an interrupt or a full disk while writing leaves the file that was there before (or none), never a
truncated one.  An operating-system error (no space left, a read-only or missing folder) becomes an
:class:`~mvpose.errors.OutputWriteError` whose message names the file and what to do.
"""

from __future__ import annotations

import errno
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from mvpose.errors import OutputWriteError

#: Temporary files are named ``.<stem>.partial-<pid><suffix>`` (hidden; the suffix kept for writers that go by it).
PARTIAL_MARK = ".partial-"

_NO_SPACE = {errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC)}
_READ_ONLY = {errno.EROFS, errno.EACCES, errno.EPERM}


def free_bytes(path: str | Path) -> int | None:
    """Free bytes on the device of ``path`` (its nearest existing folder); None when it cannot be asked."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return int(shutil.disk_usage(p).free)
    except OSError:
        return None


def _mib(n: int | None) -> str:
    return "?" if n is None else f"{n / 2**20:.1f} MiB"


def output_error(exc: BaseException, path: str | Path, hint: str = "") -> OutputWriteError:
    """``exc`` (an OSError, or h5py's RuntimeError that quotes an errno) as an :class:`OutputWriteError` for ``path``.

    ``hint``: what else the user should know (e.g. how to continue the run), appended to the message.
    """
    if isinstance(exc, OutputWriteError):
        return exc
    path = Path(path)
    folder = path.parent
    code = getattr(exc, "errno", None)
    text = str(exc)
    if code is None:  # h5py reports HDF5's failed writes as RuntimeError / OSError with the errno in the text
        for c, marks in ((errno.ENOSPC, ("errno = 28", "No space left")), (errno.EROFS, ("Read-only",))):
            if any(m in text for m in marks):
                code = c
    if code in _NO_SPACE:
        message = (
            f"no space left on the device of {folder} while writing {path.name} ({_mib(free_bytes(folder))} free); "
            "free some space or choose another folder"
        )
    elif code in _READ_ONLY:
        message = (
            f"cannot write {path}: {folder} is read-only or not writable by this user; choose another folder or "
            "change its permissions"
        )
    elif code == errno.ENOENT:
        message = f"cannot write {path}: the folder {folder} does not exist (or was removed while writing)"
    elif code in (errno.ENOTDIR, errno.EEXIST):
        message = f"cannot write {path}: a file is in the way of the folder {folder}"
    else:
        reason = getattr(exc, "strerror", None) or text
        message = f"cannot write {path}: {reason}"
    if hint:
        message = f"{message}. {hint}"
    return OutputWriteError(message)


def make_folder(path: str | Path, hint: str = "") -> Path:
    """``path`` created with its parents (an existing folder is kept); a failure is an OutputWriteError."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        err = output_error(exc, path / ".", hint)
        if getattr(exc, "errno", None) in _READ_ONLY:
            err = OutputWriteError(
                f"cannot create the folder {path}: {path.parent} is read-only or not writable by this user; "
                f"choose another folder{'. ' + hint if hint else ''}"
            )
        raise err from None
    return path


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | Path, hint: str = "") -> Iterator[Path]:
    """A temporary path beside ``path`` to write the whole file into; renamed onto ``path`` when the block ends.

    When the block raises, the temporary file is removed and ``path`` is left as it was; an OSError (from the
    block or the rename) is raised as an :class:`OutputWriteError` (``hint`` appended to its message).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}{PARTIAL_MARK}{os.getpid()}{path.suffix}")
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        raise output_error(exc, path, hint) from None
    finally:
        with suppress(OSError):
            tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str, hint: str = "") -> Path:
    """Write ``text`` (UTF-8) to ``path`` whole or not at all; returns the path."""
    path = Path(path)
    with atomic_path(path, hint) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def remove_partial_files(folder: str | Path) -> list[Path]:
    """Remove the temporary files a killed writer left in ``folder`` (see :data:`PARTIAL_MARK`); returns them."""
    folder = Path(folder)
    gone = []
    if folder.is_dir():
        for p in folder.iterdir():
            if p.name.startswith(".") and PARTIAL_MARK in p.name and p.is_file():
                with suppress(OSError):
                    p.unlink()
                    gone.append(p)
    return gone
