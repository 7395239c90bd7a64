"""A stream's frames under a corruption: per-frame models, frame maps, other streams untouched, memory."""

import numpy as np
import pytest

from uavfuse.degrade import LOST, corrupt, frame_maps
from uavfuse.degrade.apply import degrade_frames
from uavfuse.errors import ConfigError

N = 120


def frames(n=N):
    """Frame t is a 24x32 image of value t % 250 (so a shown frame names its source)."""
    for t in range(n):
        yield np.full((24, 32, 3), t % 250, np.uint8)


BOXES = np.tile([8.0, 6.0, 6.0, 5.0], (N, 1))
BOXES[::7] = np.nan  # absent now and then


def shown(modality, corruption, severity, seed=0):
    return list(degrade_frames(frames(), BOXES, modality, corruption, severity, seed=seed, sequence="s"))


def test_a_per_frame_corruption_is_corrupt_of_each_frame_with_its_box():
    out = shown("infrared", ("infrared", "crossover"), 3)
    for t, (frame, got) in enumerate(zip(frames(), out, strict=True)):
        box = None if np.isnan(BOXES[t]).any() else BOXES[t]
        expected = corrupt(frame, "infrared", "crossover", 3, seed=0, sequence="s", frame=t, box=box)
        np.testing.assert_array_equal(got, expected)


def test_dropout_shows_no_frame_or_earlier_frames_as_its_map_says():
    out = shown("visible", ("both", "dropout"), 4)
    frame_map = frame_maps(N, "both", "dropout", 4, seed=0, sequence="s")["visible"]
    for t, got in enumerate(out):
        if frame_map[t] == LOST:
            assert got is None
        else:
            assert (got == frame_map[t] % 250).all()
    assert (frame_map == LOST).any() and ((frame_map != LOST) & (frame_map != np.arange(N))).any()


def test_offset_lags_only_the_visible_stream():
    lagged = shown("visible", ("both", "offset"), 4)
    assert [int(f[0, 0, 0]) for f in lagged] == [max(t - 8, 0) for t in range(N)]
    unchanged = shown("infrared", ("both", "offset"), 4)
    assert [int(f[0, 0, 0]) for f in unchanged] == list(range(N))


@pytest.mark.parametrize(
    ("modality", "corruption", "severity"),
    [
        ("infrared", ("visible", "haze"), 4),  # the other stream's corruption
        ("infrared", ("visible", "dropout"), 4),
        ("visible", ("visible", "haze"), 0),  # severity 0
        ("visible", ("both", "dropout"), 0),
    ],
)
def test_what_a_corruption_does_not_touch_is_passed_through_unchanged(modality, corruption, severity):
    source = list(frames())
    out = list(degrade_frames(iter(source), BOXES, modality, corruption, severity, seed=0, sequence="s"))
    assert all(a is b for a, b in zip(out, source, strict=True))  # the very arrays: bit for bit


def test_memory_stays_bounded_on_a_long_stream():
    n, alive, peak = 5000, set(), 0

    class Frame(np.ndarray):
        def __del__(self):
            alive.discard(id(self))

    def tracked():
        nonlocal peak
        for t in range(n):
            frame = np.full((4, 4, 3), t % 250, np.uint8).view(Frame)
            alive.add(id(frame))
            peak = max(peak, len(alive))
            yield frame

    boxes = np.full((n, 4), np.nan)
    for got in degrade_frames(tracked(), boxes, "visible", ("both", "offset"), 4, seed=0, sequence="s"):
        del got
    assert peak <= 8 + 3  # the 8-frame lag plus the frames in flight, not the 5000 frames


def test_an_unknown_corruption_is_named():
    with pytest.raises(ConfigError, match="unknown corruption visible/fog"):
        shown("visible", ("visible", "fog"), 1)
