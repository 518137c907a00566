"""Exceptions raised by mvpose, with messages written for the user.

Every error says what is wrong, where (file, key, camera, frame) and how to
fix it.  The command line catches :class:`MvposeError` and prints the
message without a traceback.
"""

from __future__ import annotations


class MvposeError(Exception):
    """Base class of all errors mvpose raises on purpose."""


class ConfigError(MvposeError, ValueError):
    """A configuration file or value is malformed (bad key, type or range)."""


class CalibrationError(MvposeError, ValueError):
    """A calibration file is missing, malformed, or does not match the data."""


class SequenceError(MvposeError, ValueError):
    """A sequence folder is malformed: missing camera, unreadable video, ..."""


class LibraryError(MvposeError, ValueError):
    """A library file is missing, corrupt, truncated, or built for another body model or grid."""


class OutputWriteError(MvposeError, OSError):
    """A file could not be written (no space left, a read-only or missing folder, ...); the message says what to do.

    Files are written whole or not at all (:mod:`mvpose.atomic_files`), so what was written before stays.
    """
