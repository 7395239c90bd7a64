"""The streaming loop's parts: background threads, the annotated frame, the JSON rows, live pairing."""

import json
import threading
import time

import numpy as np
import pytest

from uavfuse.errors import DatasetError
from uavfuse.fusion.methods import Method, apply_method, stream_conflict
from uavfuse.records.paired import pair_sequence_batch
from uavfuse.streaming.annotate import (
    HEADER,
    HELD_BACK,
    REPORTED,
    FusedView,
    StreamView,
    annotate,
    canvas_size,
)
from uavfuse.streaming.pipeline import BatchDecisions
from uavfuse.streaming.run import frame_rows
from uavfuse.streaming.threads import Sink, prefetch


def test_prefetch_keeps_order_stays_bounded_and_raises_the_producers_error():
    produced = []

    def items():
        for i in range(10):
            produced.append(i)
            yield i

    stream = prefetch(items(), depth=2)
    assert next(stream) == 0
    time.sleep(0.2)
    assert len(produced) <= 4  # the item handed over, two waiting, one blocked on the full queue
    assert list(stream) == list(range(1, 10))

    def broken():
        yield 1
        raise DatasetError("frame 1 cannot be read")

    with pytest.raises(DatasetError, match="frame 1 cannot be read"):
        list(prefetch(broken()))


def test_prefetch_stops_its_thread_when_the_consumer_stops_early():
    closed = threading.Event()

    def endless():
        try:
            while True:
                yield 0
        finally:
            closed.set()

    stream = prefetch(endless(), depth=1)
    next(stream)
    stream.close()
    assert closed.wait(2.0)


def test_the_sink_consumes_everything_and_raises_the_consumers_error():
    seen = []
    with Sink(seen.append, depth=1) as sink:
        for i in range(5):
            sink.put(i)
    assert seen == list(range(5))

    def fail(item):
        raise OSError(f"disk full at {item}")

    sink = Sink(fail)
    sink.put(0)
    with pytest.raises(OSError, match="disk full at 0"):
        for i in range(1, 100):
            sink.put(i)
            time.sleep(0.01)
        sink.close()


def _view(size, box):
    frame = np.full((size[1], size[0], 3), 90, dtype=np.uint8)
    return StreamView(frame, None if box is None else np.array(box, float), 0.9, 0.1, 0.02)


@pytest.mark.parametrize(("emitted", "colour"), [(True, REPORTED), (False, HELD_BACK)])
def test_the_selected_view_is_framed_green_when_reported_orange_when_held_back(emitted, colour):
    sizes = {"visible": (384, 216), "infrared": (320, 256)}
    size = canvas_size(sizes)
    assert size[0] % 2 == 0 and size[1] % 2 == 0 and size[1] == 256 + HEADER
    views = {"visible": _view(sizes["visible"], [10, 10, 20, 12]), "infrared": _view(sizes["infrared"], None)}
    fused = FusedView("dbf", 0.9, 0.0, 0.1, 0.0, "visible", emitted)
    image = annotate(views, fused, size)
    assert image.shape == (size[1], size[0], 3) and image.dtype == np.uint8
    assert tuple(image[HEADER + 1, 40]) == colour  # the selected (left) view's frame
    right = round(384 * 256 / 216) + 40
    assert tuple(image[HEADER + 1, right]) not in (REPORTED, HELD_BACK)  # the other view is not framed


def test_a_frame_row_is_json_with_null_for_what_was_not_detected():
    columns = {
        m: {
            "frame": np.array([0, 1]),
            "gt_exist": np.array([True, False]),
            "gt_x": np.array([1.0, np.nan]),
            "gt_y": np.array([1.0, np.nan]),
            "gt_w": np.array([4.0, np.nan]),
            "gt_h": np.array([4.0, np.nan]),
            "detected": np.array([True, False]),
            "box_x": np.array([1.0, np.nan]),
            "box_y": np.array([1.0, np.nan]),
            "box_w": np.array([4.0, np.nan]),
            "box_h": np.array([4.0, np.nan]),
            "objectness": np.array([0.9, np.nan]),
            "b_uav": np.array([0.8, 0.0]),
            "b_bg": np.array([0.1, 0.0]),
            "u": np.array([0.1, 1.0]),
            "sigma2": np.array([0.01 if m == "visible" else 0.02, np.inf]),
            "frame_w": np.array([10, 10]),
            "frame_h": np.array([10, 10]),
        }
        for m in ("visible", "infrared")
    }
    paired = pair_sequence_batch("seq", columns)
    out = apply_method(Method("abf"), paired)
    emitted = out.emitted(0.5)
    rows = frame_rows(BatchDecisions(None, paired, out, emitted, stream_conflict(paired, "vacuous"), None))
    assert json.loads(json.dumps(rows)) == rows
    first, second = rows
    assert first["emitted"] and first["source"] == "visible" and first["box"] == [1.0, 1.0, 4.0, 4.0]
    assert second == {
        "frame": 1,
        "emitted": False,
        "box": None,
        "source": None,
        "b_uav": 0.0,
        "b_bg": 0.0,
        "u": 1.0,
        "conflict": 0.0,
        "sigma2": None,
        "streams": {m: {"box": None, "b_uav": 0.0, "b_bg": 0.0, "u": 1.0, "sigma2": None} for m in columns},
    }


def test_live_pairing_needs_the_same_frames_in_every_stream():
    a = {"frame": np.array([0, 1])}
    with pytest.raises(DatasetError, match="seq: the streams' batches must hold the same frames"):
        pair_sequence_batch("seq", {"visible": a, "infrared": {"frame": np.array([0, 2])}})
