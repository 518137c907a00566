"""Turn library errors into clean command-line messages (no tracebacks)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import click

from mvpose.errors import MvposeError


def user_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator: report :class:`MvposeError` as ``Error: <message>`` with exit status 1 (click)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except MvposeError as exc:
            raise click.ClickException(str(exc)) from None

    return wrapper
