"""Detect-track switching: the state machine on scripted opinions, the calibration, the sensitivity grid."""

import math

import numpy as np
import pytest

from uavfuse.errors import ConfigError
from uavfuse.switching.switcher import (
    DETECT,
    TRACK,
    Signal,
    Step,
    Switcher,
    Thresholds,
    calibrate_thresholds,
    sensitivity_grid,
)

THRESHOLDS = Thresholds(cls_det=0.3, loc_det=0.5, cls_trk=0.4, loc_trk=0.8)
CONFIDENT = Signal(True, 0.1, 0.2)
UNSURE = Signal(True, 0.35, 0.2)  # passes tracking (u < 0.4), not detection (u ≥ 0.3)
LOOSE = Signal(True, 0.1, 0.6)  # passes tracking (σ̂² < 0.8), not detection (σ̂² ≥ 0.5)
BACKGROUND = Signal(False, 0.1, 0.2)
NOTHING = Signal(False, 1.0, math.inf)


def test_a_signal_passes_only_with_a_box_the_class_condition_and_both_signals_below_their_thresholds():
    assert CONFIDENT.passes(0.3, 0.5)
    assert not Signal(True, 0.3, 0.2).passes(0.3, 0.5)  # u = θ is not below it
    assert not Signal(True, 0.1, 0.5).passes(0.3, 0.5)
    assert not BACKGROUND.passes(0.3, 0.5) and not NOTHING.passes(2.0, math.inf)


def test_the_state_machine_on_a_scripted_sequence():
    switch = Switcher(THRESHOLDS)
    script = [
        # (detection, tracking or None) → expected step
        ((NOTHING, None), Step(DETECT, False, DETECT)),  # nothing: stay in DETECT
        ((UNSURE, None), Step(DETECT, False, DETECT)),  # too unsure to start tracking
        ((CONFIDENT, None), Step(DETECT, True, TRACK)),  # a confident detection starts tracking
        ((NOTHING, UNSURE), Step(TRACK, True, TRACK)),  # tracking maintained on the looser thresholds
        ((NOTHING, LOOSE), Step(TRACK, True, TRACK)),
        ((NOTHING, BACKGROUND), Step(DETECT, False, DETECT)),  # tracking lost, no detection: back to DETECT
        ((CONFIDENT, None), Step(DETECT, True, TRACK)),
        ((CONFIDENT, NOTHING), Step(DETECT, True, TRACK)),  # tracking lost, the same frame re-initialises
        ((LOOSE, Signal(True, 0.45, 0.1)), Step(DETECT, False, DETECT)),  # neither passes
    ]
    for (detection, tracking), expected in script:
        assert switch.step(detection, tracking) == expected
        assert switch.state == expected.next_state


def test_tracking_needs_its_signal():
    switch = Switcher(THRESHOLDS)
    switch.step(CONFIDENT)
    with pytest.raises(ValueError, match="needs the tracking signal"):
        switch.step(CONFIDENT)


def test_thresholds_are_the_95th_percentiles_of_the_successful_frames():
    rng = np.random.default_rng(0)
    u_init, s_init, u_trk, s_trk = (
        rng.random(50),
        rng.gamma(2.0, 0.1, 50),
        rng.random(80),
        rng.gamma(2.0, 0.2, 80),
    )
    got = calibrate_thresholds(u_init, s_init, u_trk, s_trk)
    expected = [np.percentile(v, 95) for v in (u_init, s_init, u_trk, s_trk)]
    assert [got.cls_det, got.loc_det, got.cls_trk, got.loc_trk] == expected
    # hand value: the 95th percentile of 0, 1, …, 20 is 19 (linear interpolation)
    ramp = np.arange(21.0)
    assert calibrate_thresholds(ramp, ramp, ramp, ramp) == Thresholds(19.0, 19.0, 19.0, 19.0)
    # frames without a box (σ̂² = +inf) carry no σ̂² to calibrate from
    assert calibrate_thresholds([0.5], [0.2, math.inf], [0.5], [0.3]).loc_det == 0.2
    with pytest.raises(ConfigError, match="no successful frame to calibrate θ_cls_trk"):
        calibrate_thresholds([0.5], [0.2], [], [0.3])


def test_the_sensitivity_grid_moves_one_threshold_at_a_time_by_a_quarter_of_itself():
    grid = sensitivity_grid(Thresholds(0.3, 0.004, 0.4, math.inf))
    assert grid[0] == ("all", 0.0, Thresholds(0.3, 0.004, 0.4, math.inf))
    moved = {(name, offset): t for name, offset, t in grid[1:]}
    assert set(moved) == {
        (n, o) for n in ("cls_det", "loc_det", "cls_trk") for o in (-0.25, 0.25)
    }  # inf stays
    small = moved[("loc_det", -0.25)]
    assert small.loc_det == pytest.approx(0.003) and (small.cls_det, small.cls_trk) == (0.3, 0.4)
    assert moved[("cls_trk", 0.25)].cls_trk == pytest.approx(0.5)
    with pytest.raises(ConfigError, match="sensitivity step"):
        sensitivity_grid(Thresholds(0.3, 0.1, 0.4, 0.8), 1.0)
    with pytest.raises(ConfigError, match="must be > 0"):
        Thresholds(0.0, 0.1, 0.1, 0.1)
