"""The error raised for malformed export files (TRC, JSON, BVH read back)."""

from __future__ import annotations

from mvpose.errors import MvposeError


class ExportFormatError(MvposeError, ValueError):
    """An exported results file is missing or malformed (the message names file and line)."""
