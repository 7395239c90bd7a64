"""Lazily exported names of a package (PEP 562), so that importing the package stays cheap.

A package that re-exports a heavy module's names (Lightning, pandas, the synthetic generator) sets
``__getattr__ = lazy_exports(__name__, {name: module})``: each name is imported from its module on first
access and then kept in the package, so only the code that uses it pays for the import.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, names: Mapping[str, str]) -> Callable[[str], Any]:
    """The module ``__getattr__`` of ``package`` that imports ``names`` (``{name: module}``) on first
    access; any other name is an ``AttributeError``, as for a plain module."""

    def __getattr__(name: str) -> Any:
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(names[name]), name)
        setattr(sys.modules[package], name, value)
        return value

    return __getattr__
