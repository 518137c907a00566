"""Turn library errors into clean command-line messages (no tracebacks)."""

from __future__ import annotations

import functools
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import click

from mvpose.errors import MvposeError
from mvpose.export.errors import RunInterrupted

#: Exit status of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, the shell's convention).
INTERRUPTED_EXIT = 130


def _os_message(exc: OSError) -> str:
    where = exc.filename if exc.filename is not None else ""
    reason = exc.strerror or str(exc)
    return f"{where}: {reason}" if where else reason


def user_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator: report :class:`MvposeError` (and an operating-system error: a full disk, a read-only folder) as
    ``Error: <message>`` with exit status 1 (click); a :class:`RunInterrupted` run's message with exit status 130."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except RunInterrupted as exc:
            click.echo(f"Interrupted: {exc}", err=True)
            sys.exit(INTERRUPTED_EXIT)
        except MvposeError as exc:
            raise click.ClickException(str(exc)) from None
        except OSError as exc:
            raise click.ClickException(_os_message(exc)) from None

    return wrapper


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Inside the block SIGTERM (``kill``, a job scheduler's stop) interrupts like Ctrl-C, so a run can save what it
    finished; outside it, and off the main thread, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
