"""The errors of writing and reading results: malformed export files, failed writes, interrupted runs."""

from __future__ import annotations

from mvpose.errors import MvposeError, OutputWriteError


class ExportFormatError(MvposeError, ValueError):
    """An exported results file is missing or malformed (the message names file and line)."""


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by an interrupt (Ctrl-C, SIGTERM) after saving what it finished; the message says how to go on."""


__all__ = ["ExportFormatError", "OutputWriteError", "RunInterrupted"]
