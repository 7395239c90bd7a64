"""The conditions of a robustness study: every corruption of ``degrade`` at severity 0 (clean) to 4.

A condition is one corruption (``scope``: ``visible``, ``infrared`` or ``both``, and its ``name``) at one
severity; severity 0 is the clean frames (the same records for every corruption), listed under each
corruption so that its rows start each severity curve. The streams a condition shows corrupted frames
(``Degradation.touches``) get records of their own; every other stream reuses its clean records.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from uavfuse.degrade import KNOWN, SCOPES, SEVERITIES, Degradation, known_names
from uavfuse.errors import ConfigError


@dataclass(frozen=True)
class Condition:
    """One corruption (``scope``/``name``) at ``severity`` 0–4."""

    scope: str
    name: str
    severity: int

    @property
    def clean(self) -> bool:
        return self.severity == 0

    def degradation(self, seed: int) -> Degradation:
        """This condition under study seed ``seed`` (its randomness drawn from that seed)."""
        return Degradation(self.scope, self.name, self.severity, seed)

    def touched(self, modalities: Sequence[str]) -> tuple[str, ...]:
        """The streams of ``modalities`` whose frames this condition changes (none when clean)."""
        probe = self.degradation(0)
        return tuple(m for m in modalities if probe.touches(m))


def conditions(corruptions: Mapping[str, Sequence[str]], severities: Sequence[int]) -> list[Condition]:
    """Every (corruption, severity) of ``degrade`` (``corruptions``: scope → names), severity 0 first for
    each corruption; ConfigError naming the ``degrade`` key of an unknown scope, name or severity."""
    for severity in severities:
        if isinstance(severity, bool) or severity not in SEVERITIES[1:]:
            raise ConfigError(f"degrade.severities: {severity!r} is not one of {SEVERITIES[1:]}")
    out = []
    for scope, names in corruptions.items():
        if scope not in SCOPES:
            raise ConfigError(f"degrade.corruptions.{scope}: unknown scope; expected one of {SCOPES}")
        for name in names:
            if (scope, name) not in KNOWN:
                raise ConfigError(
                    f"degrade.corruptions.{scope}: unknown corruption {name!r}; known: {known_names(scope)}"
                )
            out += [Condition(scope, name, s) for s in (0, *sorted(set(severities)))]
    if not out:
        raise ConfigError("degrade.corruptions is empty: select corruptions, e.g. degrade=all")
    return out


def parse_corruption(text: str, key: str) -> tuple[str, str]:
    """``"scope/name"`` → (scope, name); ConfigError naming ``key`` otherwise."""
    scope, _, name = str(text).partition("/")
    if (scope, name) not in KNOWN:
        raise ConfigError(f"{key}: unknown corruption {text!r}; expected scope/name, one of {known_names()}")
    return scope, name
