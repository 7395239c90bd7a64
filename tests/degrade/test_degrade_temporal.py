"""Temporal corruptions: frame maps of dropout (lost or frozen segments) and stream offset."""

import numpy as np
import pytest

from uavfuse.degrade.temporal import LOST, TEMPORAL, frame_maps
from uavfuse.errors import ConfigError


@pytest.mark.parametrize(("modality", "name"), sorted(TEMPORAL))
def test_severity_zero_is_the_identity_and_maps_are_deterministic(modality, name):
    clean = frame_maps(40, modality, name, 0, seed=0, sequence="s")
    assert all(np.array_equal(m, np.arange(40)) for m in clean.values())
    for severity in range(1, 5):
        a = frame_maps(200, modality, name, severity, seed=3, sequence="s")
        b = frame_maps(200, modality, name, severity, seed=3, sequence="s")
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
        assert any(not np.array_equal(m, np.arange(200)) for m in a.values())


def test_dropout_covers_its_fraction_with_black_or_frozen_segments():
    for severity, fraction in enumerate(TEMPORAL[("visible", "dropout")][1]):
        if severity == 0:
            continue
        (frame_map,) = frame_maps(400, "visible", "dropout", severity, seed=1, sequence="s").values()
        changed = frame_map != np.arange(400)
        assert fraction <= changed.mean() < fraction + 15 / 400 + 0.02
        frozen = changed & (frame_map != LOST)
        # a frozen frame repeats an earlier frame: the last one before its segment
        assert (frame_map[frozen] < np.arange(400)[frozen]).all()
    maps = [frame_maps(400, "infrared", "dropout", 4, seed=s, sequence="s")["infrared"] for s in range(6)]
    assert any((m == LOST).any() for m in maps) and any(
        ((m != LOST) & (m != np.arange(400))).any() for m in maps
    )


def test_simultaneous_dropout_hits_both_streams_at_the_same_frames():
    maps = frame_maps(300, "both", "dropout", 3, seed=2, sequence="s")
    assert maps.keys() == {"infrared", "visible"}
    np.testing.assert_array_equal(maps["visible"], maps["infrared"])
    single = frame_maps(300, "visible", "dropout", 3, seed=2, sequence="s")["visible"]
    assert not np.array_equal(single, maps["visible"])  # its own draw, not the visible one's


def test_offset_lags_the_visible_stream_by_its_frames():
    for severity, lag in enumerate((0, 1, 2, 4, 8)):
        maps = frame_maps(20, "both", "offset", severity, seed=0, sequence="s")
        assert "infrared" not in maps  # unchanged
        np.testing.assert_array_equal(maps["visible"], np.maximum(np.arange(20) - lag, 0))


def test_bad_temporal_corruptions_are_named():
    with pytest.raises(ConfigError, match="unknown temporal corruption visible/offset"):
        frame_maps(10, "visible", "offset", 1, seed=0, sequence="s")
    with pytest.raises(ConfigError, match="severity"):
        frame_maps(10, "both", "dropout", 7, seed=0, sequence="s")
