"""Writers for :class:`~uavfuse.report.layout.Table`: tidy CSV, Markdown pipe table, LaTeX tabular.

Number format: ``mean ± std`` (LaTeX ``$0.944 \\pm 0.022$``); one seed → ``0.944 ± —``
(``$0.944 \\pm \\mbox{---}$``); no finite value → ``—``. Bold: ``**…**`` / ``$\\mathbf{…}$``;
the † mark follows the number (``^{\\dagger}`` outside the bold). Cells averaged over fewer seeds
than the table's largest n carry ``(n=k)``; the note under each table states that n.

The LaTeX output is a ``tabular`` for ``\\input`` inside a table float; it needs booktabs
(``\\toprule``, ``\\cmidrule``, ``\\midrule``, ``\\bottomrule``) and amsmath (``\\text`` in a few
headers, as the study uses). Caption and notes are written as comments above it.
"""

from __future__ import annotations

import math
from pathlib import Path

from .layout import Stat, Table, Text

_TEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "—": "---",
    "–": "--",
    "−": "$-$",
    "±": r"$\pm$",
    "Σ": r"$\Sigma$",
    "θ": r"$\theta$",
    "λ": r"$\lambda$",
    "ρ": r"$\rho$",
    "σ̂²": r"$\hat{\sigma}^2$",
    "σ": r"$\sigma$",
    "²": r"$^2$",
    "↑": r"$\uparrow$",
    "↓": r"$\downarrow$",
    "†": r"$^{\dagger}$",
    "≥": r"$\geq$",
    "≤": r"$\leq$",
    "≠": r"$\neq$",
    "×": r"$\times$",
}


def tex_escape(text: str) -> str:
    """``text`` with LaTeX specials escaped and the few Greek / dash characters we use translated."""
    out, i = [], 0
    while i < len(text):
        if text.startswith("σ̂²", i):
            out.append(_TEX_SPECIAL["σ̂²"])
            i += len("σ̂²")
            continue
        out.append(_TEX_SPECIAL.get(text[i], text[i]))
        i += 1
    return "".join(out)


def _md_escape(text: str) -> str:
    return text.replace("|", r"\|")


def full_n(table: Table) -> int:
    """The largest seed count of any number in ``table`` (0 if it has none)."""
    return max((c.n for b in table.blocks for r in b.rows for c in r if isinstance(c, Stat)), default=0)


def _number(value: float, cell: Stat, tex: bool) -> str:
    text = f"{value * (100 if cell.percent else 1):.{cell.digits}{cell.fmt}}"
    if tex and cell.fmt == "e":
        mantissa, exponent = text.split("e")
        text = rf"{mantissa}\times10^{{{int(exponent)}}}"
    return text


def stat_md(cell: Stat, n_full: int) -> str:
    """Markdown of one mean ± std cell (module docs)."""
    if cell.n == 0 or not math.isfinite(cell.mean):
        return "—"
    std = _number(cell.std, cell, False) if cell.n > 1 and math.isfinite(cell.std) else "—"
    unit = " %" if cell.percent else ""
    text = f"{_number(cell.mean, cell, False)} ± {std}{unit}"
    text = f"**{text}**" if cell.bold else text
    text += "†" if cell.mark == "dagger" else ""
    return text + (f" (n={cell.n})" if cell.n < n_full else "")


def stat_tex(cell: Stat, n_full: int) -> str:
    """LaTeX of one mean ± std cell (module docs)."""
    if cell.n == 0 or not math.isfinite(cell.mean):
        return "---"
    std = _number(cell.std, cell, True) if cell.n > 1 and math.isfinite(cell.std) else r"\mbox{---}"
    body = rf"{_number(cell.mean, cell, True)} \pm {std}"
    body = rf"\mathbf{{{body}}}" if cell.bold else body
    body += r"^{\dagger}" if cell.mark == "dagger" else ""
    text = f"${body}$" + (r"\%" if cell.percent else "")
    return text + (f"~(n={cell.n})" if cell.n < n_full else "")


def _cell(cell: Stat | Text, n_full: int, tex: bool) -> str:
    if isinstance(cell, Stat):
        return stat_tex(cell, n_full) if tex else stat_md(cell, n_full)
    if tex:
        return cell.tex if cell.tex is not None else tex_escape(cell.md)
    return _md_escape(cell.md)


def seed_note(table: Table) -> str:
    """The sentence stating over how many seeds the numbers are taken."""
    n = full_n(table)
    if n == 0:
        return ""
    return f"mean ± std over n={n} seeds per cell (std ddof=1) unless marked (n=k)."


def to_markdown(table: Table) -> str:
    """The table as a Markdown pipe table followed by its caption and notes."""
    n_full = full_n(table)
    header = [_md_escape(f"{c.md} ({c.group})" if c.group else c.md) for c in table.columns]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for block in table.blocks:
        if block.title:
            lines.append(
                "| " + " | ".join([f"*{_md_escape(block.title)}*"] + [""] * (len(header) - 1)) + " |"
            )
        for row in block.rows:
            lines.append("| " + " | ".join(_cell(c, n_full, False) for c in row) + " |")
    text = "\n".join(lines) + "\n"
    extra = [table.caption, seed_note(table), *table.notes] if table.available else list(table.notes)
    return text + "".join(f"\n{line}\n" for line in extra if line)


def _group_header(table: Table) -> list[str]:
    columns = table.columns
    if not any(c.group for c in columns):
        return []
    cells, rules, i = [], [], 0
    while i < len(columns):
        j = i
        while j + 1 < len(columns) and columns[j + 1].group == columns[i].group:
            j += 1
        label = columns[i].group
        if label:
            tex = columns[i].group_tex if columns[i].group_tex is not None else tex_escape(label)
            cells.append(rf"\multicolumn{{{j - i + 1}}}{{c}}{{{tex}}}")
            rules.append(rf"\cmidrule(lr){{{i + 1}-{j + 1}}}")
        else:
            cells.extend([""] * (j - i + 1))
        i = j + 1
    return [" & ".join(cells) + r" \\", "".join(rules)]


def to_latex(table: Table) -> str:
    """The table as a booktabs ``tabular`` (module docs)."""
    n_full = full_n(table)
    width = len(table.columns)
    comments = [table.title, table.caption, seed_note(table), *table.notes]
    lines = [f"% {tex_escape(c)}" for c in comments if c]
    lines += [rf"\begin{{tabular}}{{{''.join(c.align for c in table.columns)}}}", r"\toprule"]
    lines += _group_header(table)
    lines.append(" & ".join(c.tex for c in table.columns) + r" \\")
    for block in table.blocks:
        lines.append(r"\midrule")
        if block.title:
            lines.append(rf"\multicolumn{{{width}}}{{l}}{{\textit{{{tex_escape(block.title)}}}}} \\")
        lines += [" & ".join(_cell(c, n_full, True) for c in row) + r" \\" for row in block.rows]
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def write_table(table: Table, folder: Path) -> dict[str, Path]:
    """Write ``<key>.csv`` (tidy), ``<key>.md`` and ``<key>.tex`` into ``folder``; returns the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = {ext: folder / f"{table.key}.{ext}" for ext in ("csv", "md", "tex")}
    table.tidy.to_csv(paths["csv"], index=False)
    paths["md"].write_text(f"### {table.title}\n\n{to_markdown(table)}", encoding="utf-8")
    paths["tex"].write_text(to_latex(table), encoding="utf-8")
    return paths
