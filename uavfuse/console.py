"""Plain console lines for long work (training stages, record inference).

Contract: a piece of work prints one line when it starts, a few progress lines while it runs (each
after at least ``every`` of its total *and* ``min_seconds`` since the previous line, so at most
``1 / every`` of them) and one final line, e.g.::

    [infrared seed 0] baseline    starts: 500 steps
    [infrared seed 0] baseline    250/500 steps  6.8 steps/s  ETA 37 s
    [infrared seed 0] baseline    500/500 steps  6.9 steps/s  74 s

A line is written whole to stdout and flushed at once, never with a carriage return, so lines of two
processes writing to one terminal or log file do not mix; it goes through ``tqdm.write``, which redraws
a live tqdm bar below it. Rates count only the work done since the start (a resumed stage's earlier
steps are not timed). Live bars are for :func:`interactive` processes only (:class:`Progress`).
"""

from __future__ import annotations

import math
import multiprocessing
import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

from tqdm import tqdm


def interactive() -> bool:
    """Whether this is a single interactive process: stdout is a terminal and the process is nobody's
    child (a spawned stream worker shares the terminal with its siblings, whose bars would interleave)."""
    return sys.stdout.isatty() and multiprocessing.parent_process() is None


def say(line: str) -> None:
    """Write ``line`` to stdout in one flushed write, above any live tqdm bar."""
    tqdm.write(line, file=sys.stdout)
    sys.stdout.flush()


def duration(seconds: float) -> str:
    """``74 s``, ``4 min 10 s``, ``3 h 05 min``."""
    whole = round(seconds)
    if whole < 120:
        return f"{whole} s"
    if whole < 3600:
        return f"{whole // 60} min {whole % 60:02d} s"
    minutes = round(seconds / 60)
    return f"{minutes // 60} h {minutes % 60:02d} min"


def _rate(per_second: float) -> str:
    return f"{per_second:.1f}" if per_second >= 0.95 else f"{per_second:.2g}"


class ProgressLine:
    """The start, progress and final lines (module docs) of ``total`` ``unit`` of work ``what`` on
    ``label`` (e.g. ``infrared seed 0``); call :meth:`start`, then :meth:`update` as often as wanted,
    then :meth:`finish`, each with the count done so far."""

    def __init__(
        self,
        label: str,
        what: str,
        total: int,
        unit: str,
        *,
        every: float = 0.1,
        min_seconds: float = 30.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.prefix = f"[{label}] {what:<10}"
        self.total = int(total)
        self.unit = unit
        self.min_seconds = min_seconds
        self._stride = max(1, math.ceil(every * self.total))
        self._clock = clock
        self._first = self._next = 0
        self._started = self._last = 0.0

    def start(self, done: int = 0) -> None:
        self._first, self._next = done, done + self._stride
        self._started = self._last = self._clock()
        if done:
            say(f"{self.prefix}  resumes at {done}/{self.total} {self.unit}")
        else:
            say(f"{self.prefix}  starts: {self.total} {self.unit}")

    def update(self, done: int) -> None:
        now = self._clock()
        due = self._next <= done < self.total and now - self._last >= self.min_seconds
        if not due or now <= self._started:
            return
        rate = (done - self._first) / (now - self._started)
        eta = duration((self.total - done) / rate)
        say(f"{self.prefix}  {done}/{self.total} {self.unit}  {_rate(rate)} {self.unit}/s  ETA {eta}")
        self._next, self._last = done + self._stride, now

    def finish(self, done: int) -> None:
        seconds = self._clock() - self._started
        counted = f"{done}/{self.total} {self.unit}"
        if done > self._first and seconds > 0:
            counted += f"  {_rate((done - self._first) / seconds)} {self.unit}/s"
        say(f"{self.prefix}  {counted}  {duration(seconds)}")


class Progress:
    """A context of ``total`` ``unit`` of work: its :class:`ProgressLine` lines (the final one only when
    the work ends without an error) and, in an :func:`interactive` process, a tqdm bar too; count the
    work with :meth:`advance`. ``show`` False prints nothing; ``line_options`` go to the line."""

    def __init__(
        self, label: str, what: str, total: int, unit: str, *, show: bool = True, **line_options: Any
    ) -> None:
        self.show = show
        self.done = 0
        self._line = ProgressLine(label, what, total, unit, **line_options)
        self._bar_options = {"total": total, "desc": f"[{label}] {what}", "unit": unit, "leave": False}

    def __enter__(self) -> Progress:
        if self.show:
            self._line.start()
        self._bar = tqdm(**self._bar_options, file=sys.stdout, disable=not (self.show and interactive()))
        return self

    def advance(self, n: int = 1) -> None:
        self.done += n
        self._bar.update(n)
        if self.show:
            self._line.update(self.done)

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._bar.close()
        if self.show and kind is None:
            self._line.finish(self.done)
