"""Progress bars on stderr for long library calls that report ``progress(step, done, total)``."""

from __future__ import annotations

import sys

import click


class StepProgress:
    """One click progress bar per step, with an ETA; a new step name closes the previous bar."""

    def __init__(self) -> None:
        self.bar = None
        self.step = None
        self.done = 0

    def __call__(self, step: str, done: int, total: int) -> None:
        if step != self.step:
            self.close()
            self.step = step
            self.done = 0
            self.bar = click.progressbar(
                length=max(total, 1), label=f"{step:<24}", show_eta=True, show_pos=True, file=sys.stderr
            )
            self.bar.__enter__()
        self.bar.update(done - self.done)
        self.done = done

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None
