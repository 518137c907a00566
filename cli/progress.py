"""Progress on stderr for long library calls that report ``progress(step, done, total)``.

On a terminal: one click progress bar per step, with an ETA.  Otherwise (a log
file, a pipe, CI): a plain line per step when it starts and then at most every
``interval_s`` seconds and when it ends, with the count, the elapsed time and the ETA.
With a ``unit`` (e.g. ``"frames"``) both also show the rate so far, in units per second.
"""

from __future__ import annotations

import sys
import time

import click


def _hms(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}"


class StepProgress:
    """Reports each step's progress; a new step name closes the previous one."""

    def __init__(self, stream=None, *, interval_s: float = 30.0, unit: str | None = None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.unit = unit
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty and isatty())
        self.interval_s = float(interval_s)
        self.bar = None
        self.step = None
        self.step_unit = unit
        self.done = 0
        self.t0 = 0.0
        self.last_line = 0.0

    def __call__(self, step: str, done: int, total: int, unit: str | None = None) -> None:
        """Report ``done`` of ``total`` for ``step``; ``unit`` names what is counted in this step (else the
        progress's own unit)."""
        if step != self.step:
            self.close()
            self.step = step
            self.step_unit = unit or self.unit
            self.done = 0
            self.t0 = self.last_line = time.monotonic()
            if self.tty:
                self.bar = click.progressbar(
                    length=max(total, 1),
                    label=f"{step:<24}",
                    show_eta=True,
                    show_pos=True,
                    file=self.stream,
                    item_show_func=None if self.step_unit is None else (lambda rate: rate),
                )
                self.bar.__enter__()
            else:
                click.echo(f"{step}: {done}/{total}", file=self.stream)
        if self.bar is not None:
            self.bar.update(done - self.done, self._rate(done, time.monotonic() - self.t0))
        elif done != self.done:
            now = time.monotonic()
            if done >= total or now - self.last_line >= self.interval_s:
                elapsed = now - self.t0
                eta = elapsed / done * (total - done) if done > 0 else float("nan")
                pct = 100.0 * done / max(total, 1)
                eta_s = _hms(eta) if eta == eta else "?"
                rate = self._rate(done, elapsed)
                click.echo(
                    f"{step}: {done}/{total} ({pct:.0f} %), {_hms(elapsed)} elapsed, ETA {eta_s}"
                    + (f", {rate}" if rate else ""),
                    file=self.stream,
                )
                self.last_line = now
        self.done = done

    def _rate(self, done: int, elapsed: float) -> str | None:
        """``"2.5 frames/s"`` (the unit's rate since the step began), or None without a unit or time."""
        if self.step_unit is None or done <= 0 or elapsed <= 0:
            return None
        return f"{done / elapsed:.3g} {self.step_unit}/s"

    def close(self) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)
            self.bar = None
