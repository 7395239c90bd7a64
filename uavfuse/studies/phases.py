"""Where a study's wall time goes: seconds per phase, in the order the phases ran.

A phase is timed with :meth:`Phases.time` (``time.perf_counter`` around a block; a phase entered twice
adds up). Phases nest by name: ``build/train streams`` is a part of ``build``, so a parent's seconds
include its parts' and the parts of one parent need not cover it. Work done in worker processes is
added with :meth:`Phases.add` from what the workers measured themselves (a stage's ``train_seconds``,
a split's inference ``seconds``); such parts ran side by side, so they may add up to more than their
parent's wall time. The table is what ``profile=true`` prints at the end of a study.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator

from uavfuse.console import duration


class Phases:
    """Wall seconds per phase name (``parent/part`` for a part of ``parent``), in first-entered order."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def time(self, name: str) -> Iterator[None]:
        """Time the block as phase ``name`` (added to an earlier entry of the same name)."""
        self.seconds.setdefault(name, 0.0)  # listed where it was entered, before its parts
        started = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - started)

    def add(self, name: str, seconds: float) -> None:
        """``seconds`` more for phase ``name``."""
        self.seconds[name] = self.seconds.get(name, 0.0) + float(seconds)

    def total(self) -> float:
        """The seconds of the top-level phases (those without a ``/``)."""
        return sum(s for name, s in self.seconds.items() if "/" not in name)

    def table(self) -> str:
        """One line per phase: its name indented by depth, its wall time and its share of the total."""
        total = self.total() or 1.0
        width = max((2 * name.count("/") + len(name.rsplit("/", 1)[-1]) for name in self.seconds), default=5)
        lines = [f"{'phase':{width}s}  {'seconds':>9s}  share"]
        for name, seconds in self.seconds.items():
            label = "  " * name.count("/") + name.rsplit("/", 1)[-1]
            lines.append(f"{label:{width}s}  {seconds:9.1f}  {100 * seconds / total:4.0f} %")
        lines.append(f"{'total':{width}s}  {total:9.1f}  ({duration(total)})")
        return "\n".join(lines)
