"""Progress lines for the long steps of a frame block built from photos (feature extraction,
matching, sub-pixel refinement, incremental reconstruction).

The library prints nothing itself: a caller passes a callback that receives one line of text
(``blockgraph adjust frame`` prints it on stderr unless ``--quiet``). :func:`reporting_to` makes
a callback the one of the current context, so that the steps that
:func:`~blockgraph.features.initialise.parts_from_images` calls find it without an argument;
:class:`Progress` throttles a counted step to a line per tenth of the work or every few seconds,
and always says when the step is done.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar

__all__ = ["ProgressLine", "Progress", "reporting_to", "current_callback"]

#: receives one line of progress text
ProgressLine = Callable[[str], None]

_CALLBACK: ContextVar[ProgressLine | None] = ContextVar("blockgraph_progress", default=None)


@contextmanager
def reporting_to(callback: ProgressLine | None) -> Iterator[None]:
    """Make ``callback`` the progress callback of the body (None: no progress lines)."""
    token = _CALLBACK.set(callback)
    try:
        yield
    finally:
        _CALLBACK.reset(token)


def current_callback() -> ProgressLine | None:
    """The callback :func:`reporting_to` set, or None."""
    return _CALLBACK.get()


class Progress:
    """Lines ``"{what}: {done}/{total} {unit}{detail} ({elapsed} s)"`` for a step of ``total``
    items: after each tenth of them (``every_fraction``) or ``every_s`` seconds after the previous
    line, whichever comes first, but not within ``min_interval_s`` of the start or of the previous
    line (a step of a second gets its last line only), and once from :meth:`finish`. Silent
    without a callback (``callback`` None: the context's, :func:`current_callback`)."""

    def __init__(
        self,
        what: str,
        total: int,
        unit: str,
        callback: ProgressLine | None = None,
        every_fraction: float = 0.1,
        every_s: float = 10.0,
        min_interval_s: float = 1.0,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.what, self.total, self.unit = what, int(total), unit
        self.callback = callback if callback is not None else current_callback()
        self.every_fraction, self.every_s, self.clock = every_fraction, every_s, clock
        self.min_interval_s = min_interval_s
        self.t0 = self._last_t = clock()
        self._last_tenth = 0
        self._last_line: tuple[int, str] | None = None
        self.done = 0

    def _line(self, done: int, detail: str) -> str:
        extra = f", {detail}" if detail else ""
        return (
            f"{self.what}: {done}/{self.total} {self.unit}{extra} ({self.clock() - self.t0:.1f} s)"
        )

    def update(self, done: int, detail: str = "") -> None:
        """``done`` items of ``total`` are finished (a line when a tenth or ``every_s`` passed;
        ``detail`` is appended to it)."""
        self.done = done
        if self.callback is None or done >= self.total:  # (the last line is finish's)
            return
        now = self.clock()
        tenth = int(done / (max(self.total, 1) * self.every_fraction) + 1e-9)  # (3/15: 2)
        since = now - self._last_t
        if since >= self.min_interval_s and (tenth > self._last_tenth or since >= self.every_s):
            self._last_tenth, self._last_t = tenth, now
            self._last_line = (done, detail)
            self.callback(self._line(done, detail))

    def finish(self, detail: str = "", done: int | None = None) -> None:
        """The step's last line (``done`` items, default ``total``; none when the previous line
        said the same: a step that stopped short of its total)."""
        n = self.total if done is None else done
        if self.callback is not None and self._last_line != (n, detail):
            self.callback(self._line(n, detail))
