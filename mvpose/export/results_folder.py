"""The results folder of ``mvpose estimate`` (the cascade and the PAPF baseline): created, or resumed after checks.

Layout::

    hypotheses.h5    attrs: method, settings (JSON), sequence (JSON, :func:`sequence_identity`), sequence_path,
                     first_frame, mvpose_version, and the method's own;
                     frames/<000123>/...  one group per finished frame (the method decides what it holds)
    run.json         configuration, versions, timings, frame counts; ``complete`` false while the run is unfinished
    poses.*          pose files (:mod:`mvpose.export.results_files`)

A run records what its finished frames depend on (``settings``: configuration, library, ...), the identity of
its sequence and its first frame; ``--resume`` continues it only with the same three.  A frame is written into
a group of its own beside ``frames`` and moved into ``frames`` once complete (one link operation), and the file
is flushed, so a run stopped at any point (Ctrl-C, SIGTERM, SIGKILL, a full disk) leaves only whole frames.  Before
a frame is written the free space is checked against the largest frame so far: a disk that fills stops the
run with a clear message before HDF5 fails half way through a write.  Every other file is written whole or not
at all (:mod:`mvpose.atomic_files`).
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mvpose import __version__
from mvpose.atomic_files import (
    atomic_path,
    free_bytes,
    make_folder,
    output_error,
    remove_partial_files,
    write_text_atomic,
)
from mvpose.errors import MvposeError, OutputWriteError
from mvpose.export.errors import RunInterrupted

HYPOTHESES = "hypotheses.h5"
RUN_JSON = "run.json"
#: The body the run estimated with, when it was given one (``--body``) or adapted one (``[body_adaptation]``).
BODY_TOML = "body.toml"
#: Root-level group a frame is written into before it is moved into ``frames``.
FRAME_IN_PROGRESS = "frame_in_progress"
#: Free space kept before a frame is written: at least this, and four times the largest frame so far.
MIN_FREE_BYTES = 4 << 20
#: The PAPF baseline's files before run identities were recorded carried this ``format``.
_PAPF_FORMAT = "mvpose.papf_hypotheses/1"


def results_body(results: str | Path, body: str | Path | None = None) -> Path | None:
    """The body TOML that the poses of the results folder ``results`` belong to: ``body`` when given, else the
    folder's ``body.toml`` when it has one, else None (the generic body)."""
    if body is not None:
        return Path(body)
    path = Path(results) / BODY_TOML
    return path if path.is_file() else None


class UncheckedResumeWarning(UserWarning):
    """A resumed results folder records no settings or sequence (an older mvpose wrote it): they cannot be checked."""


def _flat(table: dict, prefix: str = "") -> dict:
    """A nested table as {"section.key": value}."""
    out = {}
    for k, v in table.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _differences(old: dict, new: dict) -> list[str]:
    a, b = _flat(old), _flat(new)
    return [
        f"{k}: {a.get(k, '(unset)')!r} -> {b.get(k, '(unset)')!r}"
        for k in sorted(set(a) | set(b))
        if a.get(k) != b.get(k)
    ]


def _listing(items: list[str], n: int = 6) -> str:
    return "; ".join(items[:n]) + (f"; and {len(items) - n} more" if len(items) > n else "")


def _attr(h5, key: str):
    value = h5.attrs.get(key)
    return value.decode() if isinstance(value, bytes) else value


@dataclass(frozen=True)
class RunIdentity:
    """What a run's finished frames depend on; a resumed run must have the same.

    method : ``cascade`` or ``papf``; settings : JSON-able (configuration, library hash, ...);
    sequence : :func:`mvpose.sequence.sequence_folder.sequence_identity` of the sequence; first_frame : the
    first frame of the range (the frames are recursive: a run that starts elsewhere differs);
    sequence_path : where the sequence was (for messages only).
    """

    method: str
    settings: dict
    sequence: dict
    first_frame: int
    sequence_path: str = ""


class ResultsFolder:
    """An open results folder: its ``hypotheses.h5`` for appending frames, and the other files written whole.

    Use :meth:`open` (after every check of the run's inputs, so that a refused run leaves no folder) as a
    context manager; :meth:`refuse_existing` answers early whether ``open`` would refuse for want of ``--resume``.
    """

    def __init__(self, path: Path, h5, identity: RunIdentity, created: bool):
        self.path = path
        self.h5 = h5
        self.identity = identity
        #: Whether this run created the folder (a run refused before its first frame then removes it again).
        self.created = created
        self._largest_frame = 0
        self._broken = False
        self._last_checkpoint = float("-inf")
        self._checkpoint_cost = 0.0

    # -- opening ----------------------------------------------------------
    @staticmethod
    def refuse_existing(path: str | Path, resume: bool) -> None:
        """Raise when ``path`` cannot take a new run: it holds results and ``resume`` is False, or it is a file."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise MvposeError(f"--out {path} is a file; give a folder for the results")
        if (path / HYPOTHESES).exists() and not resume:
            raise MvposeError(
                f"{path} already holds results ({HYPOTHESES}); pass --resume to continue, or choose another --out"
            )

    @staticmethod
    def has_finished_frames(path: str | Path) -> bool:
        """Whether ``path`` holds a hypotheses.h5 with at least one finished frame."""
        import h5py

        p = Path(path) / HYPOTHESES
        if not p.is_file():
            return False
        try:
            with h5py.File(p, "r") as h5:
                return len(h5.get("frames", {})) > 0
        except OSError:
            return False

    @classmethod
    def open(cls, path: str | Path, identity: RunIdentity, *, resume: bool) -> ResultsFolder:
        """Create ``path`` (and hypotheses.h5) or, with ``resume``, reopen it after checking that its finished frames
        were made by the same method, settings, sequence and first frame (MvposeError naming what differs)."""
        import h5py

        path = Path(path)
        cls.refuse_existing(path, resume)
        hyp = path / HYPOTHESES
        created = not path.exists()
        make_folder(path)
        remove_partial_files(path)
        try:
            h5 = h5py.File(hyp, "a")
        except OSError as exc:
            if created:  # leave no empty folder behind
                with suppress(OSError):
                    path.rmdir()
            if hyp.exists() and os.access(hyp, os.W_OK) and os.access(path, os.W_OK):
                raise MvposeError(
                    f"{hyp} cannot be read ({exc}); it is damaged. Choose another --out, or delete it to start again"
                ) from None
            raise output_error(exc, hyp) from None
        folder = cls(path, h5, identity, created)
        try:
            if len(h5.get("frames", {})):
                folder._check_resumable()
            with folder.writing():
                if FRAME_IN_PROGRESS in h5:
                    del h5[FRAME_IN_PROGRESS]
                attrs = {
                    "method": identity.method,
                    "settings": json.dumps(identity.settings, sort_keys=True),
                    "sequence": json.dumps(identity.sequence, sort_keys=True),
                    "sequence_path": identity.sequence_path,
                    "first_frame": int(identity.first_frame),
                    "mvpose_version": __version__,
                }
                changed = [k for k, v in attrs.items() if _attr(h5, k) != v]
                for k in changed:  # only what changed: a resumed run on a full disk need not write here
                    h5.attrs[k] = attrs[k]
                if changed:
                    h5.flush()
        except BaseException:
            folder.close()
            raise
        return folder

    def _check_resumable(self) -> None:
        h5, ident, out = self.h5, self.identity, self.path
        method = _attr(h5, "method") or ("papf" if _attr(h5, "format") == _PAPF_FORMAT else "cascade")
        if method != ident.method:
            raise MvposeError(
                f"{out} holds a run of --method {method}; resume it with --method {method}, or choose another --out"
            )
        first = _attr(h5, "first_frame")
        if first is not None and int(first) != int(ident.first_frame):
            raise MvposeError(
                f"{out} was started at frame {int(first)}, and a resumed run must start where it did (each frame "
                f"depends on the frames before it): pass --frames {int(first)}:B (or no --frames when it started at "
                "0), or choose another --out"
            )
        sequence = _attr(h5, "sequence")
        if sequence is None:
            warnings.warn(
                f"{out / HYPOTHESES} records no sequence identity (an older mvpose wrote it): it cannot be checked "
                "that its finished frames are of this sequence",
                UncheckedResumeWarning,
                stacklevel=4,
            )
        else:
            old = json.loads(sequence)
            if old != ident.sequence:
                where = _attr(h5, "sequence_path") or "another folder"
                what = [k for k in sorted(set(old) | set(ident.sequence)) if old.get(k) != ident.sequence.get(k)]
                raise MvposeError(
                    f"{out} holds the results of another sequence ({where}) than --seq {ident.sequence_path} "
                    f"(they differ in: {', '.join(what)}); resume it with the --seq it was started with, or choose "
                    "another --out"
                )
        settings = _attr(h5, "settings")
        if settings is None:
            warnings.warn(
                f"{out / HYPOTHESES} records no settings (an older mvpose wrote it): its finished frames cannot be "
                "checked against this configuration and library",
                UncheckedResumeWarning,
                stacklevel=4,
            )
            return
        diff = _differences(json.loads(settings), ident.settings)
        if diff:
            raise MvposeError(
                f"{out} was started with other settings than these ({_listing(diff)}); resume it with the "
                "configuration and library it was started with, or choose another --out"
            )

    # -- writing ----------------------------------------------------------
    def resume_hint(self) -> str:
        n = len(self.h5.get("frames", {})) if self.h5 is not None and not self._broken else 0
        what = "the 1 finished frame is" if n == 1 else f"the {n} finished frames are"
        kept = f"{what} kept in {self.path / HYPOTHESES}; " if n else ""
        return f"{kept}continue with the same command and --resume"

    @contextmanager
    def writing(self, name: str = HYPOTHESES) -> Iterator[None]:
        """Operating-system and HDF5 write errors inside the block as an OutputWriteError about ``name``."""
        try:
            yield
        except OutputWriteError:
            raise
        except (OSError, RuntimeError) as exc:
            if name == HYPOTHESES:
                self._broken = True
            raise output_error(exc, self.path / name, self.resume_hint()) from None

    def _file_size(self) -> int:
        try:
            return (self.path / HYPOTHESES).stat().st_size
        except OSError:
            return 0

    def check_space(self, frame: int) -> None:
        """Raise an OutputWriteError when the device lacks room for another frame (so nothing is half-written)."""
        need = max(MIN_FREE_BYTES, 4 * self._largest_frame)
        free = free_bytes(self.path)
        if free is not None and free < need:
            raise OutputWriteError(
                f"only {free / 2**20:.1f} MiB free on the device of {self.path} and a frame needs up to "
                f"{need / 2**20:.1f} MiB: stopped before frame {frame} so that {HYPOTHESES} stays whole. Free some "
                f"space; {self.resume_hint()}"
            )

    def write_frame(self, frame: int, fill: Callable[[Any], None]) -> None:
        """Write ``frame``'s group: ``fill(group)`` writes into a new group, which is then moved to
        ``frames/<frame>`` (replacing an older one) and the file flushed."""
        self.check_space(frame)
        before = self._file_size()
        h5 = self.h5
        with self.writing():
            if FRAME_IN_PROGRESS in h5:
                del h5[FRAME_IN_PROGRESS]
            fill(h5.create_group(FRAME_IN_PROGRESS))
            frames = h5.require_group("frames")
            name = f"{int(frame):06d}"
            if name in frames:  # recomputed (after a resume that could not replay it)
                del frames[name]
            h5.move(FRAME_IN_PROGRESS, f"frames/{name}")
            h5.flush()
        self._largest_frame = max(self._largest_frame, self._file_size() - before)

    def finished_frames(self) -> dict[int, Any]:
        """frame -> group of every finished frame, in frame order."""
        frames = self.h5.get("frames", {})
        out = {}
        for name in frames:
            if name.isdigit():
                out[int(name)] = frames[name]
        return dict(sorted(out.items()))

    def write_pose_files(self, stem: str, table, frame_rate: float, model, formats=None) -> list[Path]:
        """:func:`mvpose.export.results_files.write_pose_files` into the folder (each file written whole)."""
        from mvpose.export.results_files import POSE_FILE_FORMATS, write_pose_files

        try:
            return write_pose_files(self.path, stem, table, frame_rate, model, formats=formats or POSE_FILE_FORMATS)
        except OutputWriteError as exc:
            raise OutputWriteError(f"{exc}. {self.resume_hint()}") from None

    def write_run_json(self, run: dict) -> Path:
        return write_text_atomic(self.path / RUN_JSON, json.dumps(run, indent=2), self.resume_hint())

    @contextmanager
    def atomic(self, name: str) -> Iterator[Path]:
        """A temporary path to write the folder's file ``name`` into, renamed into place when the block ends."""
        with atomic_path(self.path / name, self.resume_hint()) as tmp:
            yield tmp

    # -- unfinished runs --------------------------------------------------
    def checkpoint(self, write: Callable[[], Any], every_seconds: float | None) -> None:
        """Call ``write()`` (the pose files of what is finished) when ``every_seconds`` have passed since the last
        time, or twenty times as long as it took then; None: never.  The first call writes."""
        if every_seconds is None:
            return
        now = time.perf_counter()
        if now - self._last_checkpoint < max(float(every_seconds), 20.0 * self._checkpoint_cost):
            return
        write()
        self._last_checkpoint = time.perf_counter()
        self._checkpoint_cost = self._last_checkpoint - now

    def keep_unfinished(self, exc: BaseException, n_finished: int, n_total: int, write: Callable[[], Any]) -> None:
        """After ``exc`` stopped a run: ``write()`` the pose files and run.json of its ``n_finished`` frames (when
        there are any; a failure there is only noted), then, for an interrupt, raise :class:`RunInterrupted` with
        a message that says how to continue; other errors are left to the caller to re-raise."""
        saved = ""
        if n_finished:
            try:
                write()
                saved = ", poses.*"
            except Exception as err:  # a courtesy: the frames themselves are in hypotheses.h5
                saved = f"; the pose files could not be written: {err}"
        if isinstance(exc, KeyboardInterrupt) and not isinstance(exc, RunInterrupted):
            if n_finished:
                message = (
                    f"stopped after {n_finished} of {n_total} frames; {self.path} holds them ({HYPOTHESES}{saved}): "
                    "continue with the same command and --resume"
                )
            else:
                message = "stopped before the first frame was finished; nothing was kept"
            raise RunInterrupted(message) from None

    # -- closing ----------------------------------------------------------
    def close(self) -> None:
        if self.h5 is None:
            return
        h5, self.h5 = self.h5, None
        if self._broken:
            with suppress(Exception):
                h5.close()
            return
        with self.writing():
            h5.close()

    def discard_if_unstarted(self) -> None:
        """Remove the folder again when this run created it and wrote no frame (a run refused or failed early)."""
        if not self.created:
            return
        self.close()
        import h5py

        hyp = self.path / HYPOTHESES
        with suppress(OSError):
            with h5py.File(hyp, "r") as h5:
                if len(h5.get("frames", {})):
                    return
            hyp.unlink()
        with suppress(OSError):
            self.path.rmdir()

    def __enter__(self) -> ResultsFolder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            with suppress(Exception):
                self.discard_if_unstarted()
        self.close()
