"""Detect-track switching (the study's appendix): one state machine per sequence over fused frame opinions.

Each frame offers the fused *detection* signal and, while tracking, the fused *tracking* signal: the
same operators and dynamic modality selection as the detector path (:func:`uavfuse.fusion.methods.decide`)
reduced to a :class:`Signal` — the class condition b_fused(uav) > b_fused(bg), u_fused and σ̂²_best (σ̂² of
the selected box, +inf when no stream has one). A signal *passes* thresholds (θ_cls, θ_loc) when a box
exists, the class condition holds, u_fused < θ_cls and σ̂²_best < θ_loc.

Transitions, with :class:`Thresholds` (θ_cls_det, θ_loc_det) for detection and (θ_cls_trk, θ_loc_trk) for
tracking:

- DETECT at frame t: if the detection passes the detection thresholds, the frame reports the detection's
  box and the next frame is in TRACK (the trackers take their templates from this frame's boxes);
  otherwise the frame reports nothing and the next frame is in DETECT.
- TRACK at frame t: if the tracking passes the tracking thresholds, the frame reports the tracker's box
  and stays in TRACK. Otherwise the frame falls back to DETECT at once: the detection rule decides this
  same frame (so a confident detection re-initialises the trackers without losing a frame).

Calibration (:func:`calibrate_thresholds`, one pass on val): each threshold is the 95th percentile of
u_fused and of σ̂²_best over the frames where tracking was successfully initiated (for the detection pair)
or maintained (for the tracking pair). :func:`sensitivity_grid` moves one threshold at a time by ±25 %
of its own calibrated value (relative, so a threshold far below 0.1, as θ_loc often is, moves by as
much in proportion as one near 1).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from uavfuse.errors import ConfigError

DETECT, TRACK = "DETECT", "TRACK"
PERCENTILE = 95.0
SENSITIVITY = 0.25  # the relative step of the sensitivity grid


class Signal(NamedTuple):
    """A branch's fused opinion on one frame: the class condition, u_fused and σ̂²_best (+inf: no box)."""

    says_uav: bool
    u: float
    sigma2: float

    def passes(self, theta_cls: float, theta_loc: float) -> bool:
        return bool(
            math.isfinite(self.sigma2) and self.says_uav and self.u < theta_cls and self.sigma2 < theta_loc
        )


@dataclass(frozen=True)
class Thresholds:
    """The four switching thresholds: θ_cls on u_fused and θ_loc on σ̂²_best, for detection and tracking."""

    cls_det: float
    loc_det: float
    cls_trk: float
    loc_trk: float

    def __post_init__(self) -> None:
        bad = {k: v for k, v in dataclasses.asdict(self).items() if not v > 0}
        if bad:
            raise ConfigError(f"switching thresholds must be > 0, got {bad}")


class Step(NamedTuple):
    """What one frame decided: ``state`` (the branch that decided it: DETECT, or TRACK when the tracking
    passed), ``reported`` (a box is reported, from that branch) and ``next_state``."""

    state: str
    reported: bool
    next_state: str


class Switcher:
    """The state machine of one sequence (module docs); starts in DETECT."""

    def __init__(self, thresholds: Thresholds) -> None:
        self.thresholds = thresholds
        self.state = DETECT

    def step(self, detection: Signal | Callable[[], Signal], tracking: Signal | None = None) -> Step:
        """Decide one frame from its detection signal (or a function giving it, called only when the
        detection decides the frame) and, in TRACK, its tracking signal (required then)."""
        t = self.thresholds
        if self.state == TRACK:
            if tracking is None:
                raise ValueError("in TRACK a frame needs the tracking signal")
            if tracking.passes(t.cls_trk, t.loc_trk):
                return Step(TRACK, True, TRACK)
        detection = detection() if callable(detection) else detection
        detected = detection.passes(t.cls_det, t.loc_det)
        self.state = TRACK if detected else DETECT
        return Step(DETECT, detected, self.state)


def calibrate_thresholds(
    initiated_u: Sequence[float],
    initiated_sigma2: Sequence[float],
    maintained_u: Sequence[float],
    maintained_sigma2: Sequence[float],
    percentile: float = PERCENTILE,
) -> Thresholds:
    """The thresholds as the ``percentile``-th percentiles (numpy's linear interpolation) of u_fused and
    σ̂²_best on the frames where tracking was successfully initiated and where it was maintained; a
    ConfigError when a group has no frame (nothing to calibrate from)."""
    groups = {
        "cls_det": initiated_u,
        "loc_det": initiated_sigma2,
        "cls_trk": maintained_u,
        "loc_trk": maintained_sigma2,
    }
    values = {}
    for name, signal in groups.items():
        signal = np.asarray(signal, dtype=np.float64)
        signal = signal[np.isfinite(signal)]
        if signal.size == 0:
            raise ConfigError(f"switching calibration: no successful frame to calibrate θ_{name} from")
        values[name] = float(np.percentile(signal, percentile))
    return Thresholds(**values)


def sensitivity_grid(
    thresholds: Thresholds, delta: float = SENSITIVITY
) -> list[tuple[str, float, Thresholds]]:
    """``(threshold name, relative offset, thresholds)`` for the calibrated values (offset 0, name
    ``"all"``) and for each finite threshold alone multiplied by 1 − ``delta`` and 1 + ``delta``
    (0 < ``delta`` < 1)."""
    if not 0.0 < delta < 1.0:
        raise ConfigError(f"the sensitivity step must be in (0, 1), got {delta!r}")
    grid = [("all", 0.0, thresholds)]
    for name, value in dataclasses.asdict(thresholds).items():
        if math.isfinite(value):
            for offset in (-delta, delta):
                grid.append((name, offset, dataclasses.replace(thresholds, **{name: value * (1 + offset)})))
    return grid
