"""Per-sequence challenge attributes: the uavfuse sidecar CSV and Anti-UAV410-style ``att`` files.

The Anti-UAV RGB-T release ships no attribute labels, so they come from optional files under the
dataset root. A sequence's attributes are a dict ``{"TC": bool | None, ..., "OC": bool | None,
"TC_tier": "easy" | "mid" | "hard" | None}`` with one key per ``ATTRIBUTE_FLAGS`` entry. ``None`` means
"not annotated": a sequence belongs to an attribute subset only when its flag is ``True``.

Sidecar ``<root>/attributes.csv`` (written by ``write_attributes_sidecar``, e.g. by the synthetic
generator)::

    sequence,TC,FM,SV,LI,LR,OV,OC,TC_tier
    20190925_101846_1_1,1,0,0,1,0,0,0,mid

- the header has exactly these nine columns (any order); one row per sequence, names unique; blank
  lines are skipped and cells are stripped of surrounding spaces;
- flags are ``0`` or ``1``; ``TC_tier`` is one of ``TC_TIERS`` or empty; a tier requires ``TC=1``;
  ``TC=1`` with an empty tier means "tier not annotated" (``None``).

Anti-UAV410-style ``<root>/att/<sequence>.txt`` (the layout of that benchmark's toolkit, which reads
each file with ``np.loadtxt`` after replacing commas by spaces): ten 0/1 values, comma and/or
whitespace separated, on one line or several, in the toolkit's order ``ANTIUAV410_ATT_ORDER`` = TC, OV,
SV, FM, OC, DBC, TS, SS, MS, NS. TC, OV, SV, FM and OC map onto our flags of the same name; DBC
(dynamic background clutter) and the size classes TS/SS/MS/NS have no counterpart and are dropped;
LI and LR are not annotated there (``None``), nor is the tier. A file with exactly seven values is read
in our own ``ATTRIBUTE_FLAGS`` order. Values may be written ``0``/``1`` or ``0.0``/``1.0``.

Precedence: a sequence listed in ``attributes.csv`` takes its row; otherwise its ``att`` file if one
exists; otherwise its attributes are ``None``. Sequence names are the lookup key, so they must be unique
across splits (they are in the release). Malformed files raise ``DatasetError`` naming file and line.
"""

import csv
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from uavfuse.data.layout import ATT_DIR, ATTRIBUTES_CSV
from uavfuse.errors import DatasetError

ATTRIBUTE_FLAGS = ("TC", "FM", "SV", "LI", "LR", "OV", "OC")
TC_TIERS = ("easy", "mid", "hard")
SIDECAR_COLUMNS = ("sequence", *ATTRIBUTE_FLAGS, "TC_tier")
ANTIUAV410_ATT_ORDER = ("TC", "OV", "SV", "FM", "OC", "DBC", "TS", "SS", "MS", "NS")

_CSV_FLAG_VALUES = {"0": False, "1": True}


def _tier_or_none(tc: bool | None, tier: object, where: str) -> str | None:
    """Validated TC tier: ``None`` for an empty/absent tier, else one of ``TC_TIERS`` with ``TC`` set."""
    if tier is None or tier == "":
        return None
    if tier not in TC_TIERS:
        raise DatasetError(f"{where}: TC_tier {tier!r} is not one of {', '.join(TC_TIERS)} (or empty)")
    if tc is not True:
        raise DatasetError(f"{where}: TC_tier {tier!r} given but TC is not 1")
    return str(tier)


def read_attributes_sidecar(path: str | os.PathLike) -> dict[str, dict]:
    """Read an ``attributes.csv`` sidecar into ``{sequence: {"TC": bool, ..., "TC_tier": str | None}}``."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DatasetError(f"{path}: attribute sidecar does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: attribute sidecar cannot be read ({exc})") from exc
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header is None:
        raise DatasetError(f"{path}, line 1: empty file, expected the header {','.join(SIDECAR_COLUMNS)}")
    header = [cell.strip() for cell in header]
    if sorted(header) != sorted(SIDECAR_COLUMNS):
        raise DatasetError(
            f"{path}, line 1: header {','.join(header)!r} must have exactly the columns "
            f"{','.join(SIDECAR_COLUMNS)} (any order)"
        )
    rows: dict[str, dict] = {}
    for cells in reader:
        if not any(cell.strip() for cell in cells):
            continue
        where = f"{path}, line {reader.line_num}"
        if len(cells) != len(header):
            raise DatasetError(f"{where}: {len(cells)} fields, the header has {len(header)}")
        record = dict(zip(header, (cell.strip() for cell in cells), strict=True))
        name = record["sequence"]
        if not name:
            raise DatasetError(f"{where}: empty sequence name")
        if name in rows:
            raise DatasetError(f"{where}: sequence {name!r} is listed twice")
        attrs: dict = {}
        for flag in ATTRIBUTE_FLAGS:
            value = _CSV_FLAG_VALUES.get(record[flag])
            if value is None:
                raise DatasetError(f"{where}: {flag} must be 0 or 1, got {record[flag]!r}")
            attrs[flag] = value
        attrs["TC_tier"] = _tier_or_none(attrs["TC"], record["TC_tier"], where)
        rows[name] = attrs
    return rows


def _flag_value(value: object, where: str) -> bool:
    """A flag given as bool or integer 0/1 (Python or NumPy) as a Python bool."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer) and value in (0, 1):
        return bool(value)
    raise DatasetError(f"{where}: must be a bool or 0/1, got {value!r}")


def write_attributes_sidecar(path: str | os.PathLike, rows: Mapping[str, Mapping]) -> None:
    """Write ``rows`` (``{sequence: {"TC": 0/1 or bool, ..., "TC_tier": str | None}}``) as a sidecar CSV.

    Every flag of ``ATTRIBUTE_FLAGS`` is required per row; ``TC_tier`` is optional (absent = ``None``).
    Rows are written sorted by sequence name, flags as ``0``/``1``. The file is written to a temporary
    name in the same folder and renamed over ``path``, so a crash never leaves a truncated sidecar.
    """
    path = Path(path)
    lines = []
    for name in sorted(rows):
        row = rows[name]
        where = f"{path}: sequence {name!r}"
        if not isinstance(name, str) or not name or name != name.strip():
            raise DatasetError(f"{path}: invalid sequence name {name!r}")
        unknown = set(row) - set(ATTRIBUTE_FLAGS) - {"TC_tier"}
        missing = [flag for flag in ATTRIBUTE_FLAGS if flag not in row]
        if unknown or missing:
            raise DatasetError(f"{where}: unknown keys {sorted(unknown)}, missing flags {missing}")
        flags = [_flag_value(row[flag], f"{where}: {flag}") for flag in ATTRIBUTE_FLAGS]
        tier = _tier_or_none(flags[0], row.get("TC_tier"), where)
        lines.append([name, *(int(flag) for flag in flags), tier or ""])
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow(SIDECAR_COLUMNS)
            writer.writerows(lines)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp_name, 0o644)
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise


def read_att_file(path: str | os.PathLike) -> dict:
    """Read an Anti-UAV410-style ``att/<sequence>.txt`` (10 values, or 7 in our order) into our dict."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: attribute file cannot be read ({exc})") from exc
    values: list[bool] = []
    for line_no, line in enumerate(text.splitlines(), start=1):
        for token in line.replace(",", " ").split():
            try:
                number = float(token)
            except ValueError:
                number = None
            if number not in (0.0, 1.0):
                raise DatasetError(f"{path}, line {line_no}: attribute value {token!r} is not 0 or 1")
            values.append(number == 1.0)
    if len(values) == len(ANTIUAV410_ATT_ORDER):
        given = dict(zip(ANTIUAV410_ATT_ORDER, values, strict=True))
    elif len(values) == len(ATTRIBUTE_FLAGS):
        given = dict(zip(ATTRIBUTE_FLAGS, values, strict=True))
    else:
        raise DatasetError(
            f"{path}, line {max(len(text.splitlines()), 1)}: found {len(values)} attribute values, expected "
            f"{len(ANTIUAV410_ATT_ORDER)} ({' '.join(ANTIUAV410_ATT_ORDER)}) or "
            f"{len(ATTRIBUTE_FLAGS)} ({' '.join(ATTRIBUTE_FLAGS)})"
        )
    attrs: dict = {flag: given.get(flag) for flag in ATTRIBUTE_FLAGS}
    attrs["TC_tier"] = None
    return attrs


class AttributeSource:
    """Looks up sequence attributes under one dataset root (sidecar CSV first, then ``att/``).

    Holds only the root path and, once read, the parsed sidecar: safe to pickle into DataLoader workers.
    """

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        self._sidecar: dict[str, dict] | None = None

    @property
    def sidecar_path(self) -> Path:
        return self.root / ATTRIBUTES_CSV

    def _rows(self) -> dict[str, dict]:
        if self._sidecar is None:
            path = self.sidecar_path
            self._sidecar = read_attributes_sidecar(path) if path.is_file() else {}
        return self._sidecar

    def lookup(self, sequence: str) -> dict | None:
        """Attributes of ``sequence`` (a fresh dict), or ``None`` when no file lists it."""
        row = self._rows().get(sequence)
        if row is not None:
            return dict(row)
        att = self.root / ATT_DIR / f"{sequence}.txt"
        return read_att_file(att) if att.is_file() else None
