"""A report table as data, and the table helpers every study's report shares.

A :class:`Table` is a tidy frame (its CSV) and a layout: :class:`Column` headers and :class:`Block` s of rows
of cells (:class:`Stat`: a mean ± std over n seeds; :class:`Text`), which :mod:`uavfuse.report.render`
writes as Markdown and LaTeX. :func:`aggregate` reduces per-seed values to the cells' statistics (std with
ddof=1, each cell its own n of finite values), :func:`bold_best` marks the best displayed mean, and
:func:`ordered_methods` / :data:`DISPLAY` give the study's method order and names. The study's own tables
are :mod:`uavfuse.report.tables`; the robustness and detect-track studies build theirs from these pieces.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from uavfuse.names import REPORT_ORDER

DISPLAY = {
    "ir": "IR",
    "rgb": "RGB",
    "abf": "ABF",
    "dbf": "DBF",
    "dbf_doc": "DBF-doc",
    "naive": "Naive",
    "gated": "Gated",
    "dms": "DMS",
}


@dataclass(frozen=True)
class Stat:
    """A mean ± std over ``n`` seeds, shown with ``digits`` decimals (``fmt`` "f") or significant
    digits in scientific notation (``fmt`` "e"); ``percent`` shows 100 × value with a % sign."""

    mean: float
    std: float
    n: int
    digits: int = 3
    fmt: str = "f"
    percent: bool = False
    bold: bool = False
    mark: str = ""

    def rounded(self) -> float:
        """The mean as displayed (for ranking ties)."""
        value = self.mean * (100 if self.percent else 1)
        return float(f"{value:.{self.digits}{self.fmt}}")


@dataclass(frozen=True)
class Text:
    """A text cell; ``tex`` is raw LaTeX (None → ``md`` escaped)."""

    md: str
    tex: str | None = None


Cell = Stat | Text


@dataclass(frozen=True)
class Column:
    """A column header (Markdown and raw LaTeX), its LaTeX alignment and optional spanning group
    (``group_tex``: its raw LaTeX, None → ``group`` escaped)."""

    md: str
    tex: str
    align: str = "c"
    group: str = ""
    group_tex: str | None = None


@dataclass(frozen=True)
class Block:
    """Rows separated from the next block by a rule; ``title`` is a full-width italic row above."""

    rows: tuple[tuple[Cell, ...], ...]
    title: str = ""


@dataclass(frozen=True)
class Table:
    """One table: ``key`` is the file stem; ``tidy`` the CSV; ``available`` False means the table
    holds a single note (``tidy`` then has one ``note`` column)."""

    key: str
    title: str
    caption: str
    tidy: pd.DataFrame
    columns: tuple[Column, ...]
    blocks: tuple[Block, ...]
    notes: tuple[str, ...] = ()
    available: bool = True


def unavailable(key: str, title: str, message: str) -> Table:
    """A table that says why it is empty, in all three formats."""
    return Table(
        key=key,
        title=title,
        caption=message,
        tidy=pd.DataFrame({"note": [message]}),
        columns=(Column("Note", "Note", "l"),),
        blocks=(Block(((Text(message),),)),),
        available=False,
    )


def aggregate(tidy: pd.DataFrame, keys: Sequence[str], value: str = "value") -> pd.DataFrame:
    """mean, std (ddof=1), n, min, max of finite ``value`` per ``keys`` group (keys as columns)."""
    finite = tidy[np.isfinite(tidy[value].to_numpy(float))]
    grouped = finite.groupby(list(keys), sort=False)[value]
    out = grouped.agg(mean="mean", std="std", n="count", min="min", max="max").reset_index()
    out["n"] = out["n"].astype(int)
    return out


def bold_best(cells: Sequence[Stat], higher: bool | None) -> list[Stat]:
    """Bold the best displayed mean among finite, unmarked cells (all ties)."""
    if higher is None:
        return list(cells)
    ranked = [c.rounded() for c in cells if c.n > 0 and np.isfinite(c.mean) and not c.mark]
    if not ranked:
        return list(cells)
    best = max(ranked) if higher else min(ranked)
    return [
        replace(c, bold=True) if c.n > 0 and not c.mark and np.isfinite(c.mean) and c.rounded() == best else c
        for c in cells
    ]


def ordered_methods(present: Sequence[str]) -> list[str]:
    """``present`` methods in the study's order (unknown ones after, sorted)."""
    have = set(present)
    return [m for m in REPORT_ORDER if m in have] + sorted(have - set(REPORT_ORDER))
