"""Letterbox resize and the exact inverse mapping of boxes and variances."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from uavfuse.data.letterbox import (
    letterbox,
    scale_boxes_to_input,
    scale_boxes_to_original,
    scale_variances_to_original,
)
from uavfuse.errors import DatasetError


def test_shapes_padding_and_colour():
    img = np.full((480, 640, 3), 7, dtype=np.uint8)
    out, ratio, pad = letterbox(img, (640, 640))
    assert out.shape == (640, 640, 3) and out.dtype == np.uint8
    assert ratio == (1.0, 1.0) and pad == (0, 80)
    assert (out[:80] == 114).all() and (out[560:] == 114).all() and (out[80:560] == 7).all()
    # auto: pad only to the next multiple of the stride
    out, ratio, pad = letterbox(np.zeros((500, 640, 3), np.uint8), 640, stride=32, auto=True)
    assert out.shape == (512, 640, 3) and pad == (0, 6)
    # native thermal size: no resize, no padding
    out, ratio, pad = letterbox(np.zeros((512, 640, 3), np.uint8), (512, 640), color=(1, 2, 3))
    assert out.shape == (512, 640, 3) and ratio == (1.0, 1.0) and pad == (0, 0)


def test_odd_padding_is_reported_exactly():
    # 1920×1080 into 640×640: 640×360, pad 280 → 140 top, 140 bottom; 1000×333 → 640×213: pad 427 odd
    _, ratio, pad = letterbox(np.zeros((1080, 1920, 3), np.uint8), (640, 640))
    assert ratio == (640 / 1920, 360 / 1080) and pad == (0, 140)
    out, ratio, pad = letterbox(np.zeros((333, 1000, 3), np.uint8), (640, 640))
    assert ratio == (640 / 1000, 213 / 333) and pad == (0, 213)  # 427 // 2 on top, 214 below
    assert (out[:213] == 114).all() and (out[213:426] == 0).all() and (out[426:] == 114).all()


def test_image_content_lands_where_the_mapping_says():
    img = np.zeros((300, 500, 3), np.uint8)
    x1, y1, x2, y2 = 100, 60, 220, 180
    img[y1:y2, x1:x2] = 255
    out, ratio, pad = letterbox(img, (256, 256))
    ys, xs = np.nonzero(out[..., 0] > 127)
    mapped = scale_boxes_to_input(np.array([x1, y1, x2, y2], float), ratio, pad)
    found = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)
    assert np.abs(found - mapped).max() <= 1.0  # interpolation blurs by under a pixel


@settings(max_examples=40, deadline=None)
@given(
    height=st.integers(8, 1200),
    width=st.integers(8, 2000),
    out_h=st.sampled_from([256, 512, 640]),
    out_w=st.sampled_from([256, 640]),
    fracs=st.lists(st.floats(0, 1), min_size=4, max_size=4),
)
def test_round_trip_boxes_to_1e6(height, width, out_h, out_w, fracs):
    img = np.zeros((height, width, 3), np.uint8)
    _, ratio, pad = letterbox(img, (out_h, out_w))
    xa, xb = sorted((fracs[0] * width, fracs[1] * width))
    ya, yb = sorted((fracs[2] * height, fracs[3] * height))
    xyxy = np.array([[xa, ya, xb, yb]], dtype=np.float64)
    there = scale_boxes_to_input(xyxy, ratio, pad)
    assert (there[:, [0, 2]] >= pad[0] - 1e-9).all() and (there[:, [0, 2]] <= out_w - pad[0] + 1e-6).all()
    back = scale_boxes_to_original(there, ratio, pad, (height, width))
    assert np.abs(back - xyxy).max() < 1e-6
    xywh = np.array([[(xa + xb) / 2, (ya + yb) / 2, xb - xa, yb - ya]])
    back = scale_boxes_to_original(scale_boxes_to_input(xywh, ratio, pad, fmt="xywh"), ratio, pad, fmt="xywh")
    assert np.abs(back - xywh).max() < 1e-6


def test_batched_ratio_pad_clipping_and_torch_types():
    boxes = torch.tensor([[10.0, 20.0, 30.0, 40.0], [-5.0, 0.0, 700.0, 50.0]])
    ratio = torch.tensor([[0.5, 0.5], [2.0, 2.0]])
    pad = torch.tensor([[10.0, 0.0], [0.0, 20.0]])
    out = scale_boxes_to_original(boxes, ratio, pad)
    assert torch.allclose(out, torch.tensor([[0.0, 40.0, 40.0, 80.0], [-2.5, -10.0, 350.0, 15.0]]))
    clipped = scale_boxes_to_original(boxes, ratio, pad, (60, 300))
    assert torch.allclose(clipped, torch.tensor([[0.0, 40.0, 40.0, 60.0], [0.0, 0.0, 300.0, 15.0]]))
    xywh = scale_boxes_to_original(
        torch.tensor([[150.0, 25.0, 400.0, 10.0]]), (1.0, 1.0), (0, 0), (60, 300), fmt="xywh"
    )
    assert torch.allclose(xywh, torch.tensor([[150.0, 25.0, 300.0, 10.0]]))


def test_variances_divide_by_ratio_squared():
    var = np.array([[4.0, 9.0, 16.0, 25.0]])
    out = scale_variances_to_original(var, (0.5, 0.25))
    assert isinstance(out, np.ndarray)
    assert np.allclose(out, [[16.0, 144.0, 64.0, 400.0]])
    # consistency with the box map: a coordinate's std scales like the coordinate's length
    std_in = np.sqrt(var[0, 2])
    width_back = scale_boxes_to_original(np.array([[0.0, 0.0, std_in, 1.0]]), (0.5, 0.25), (0, 0), fmt="xywh")
    assert np.isclose(width_back[0, 2] ** 2, out[0, 2])


def test_bad_inputs_raise():
    with pytest.raises(DatasetError, match="uint8"):
        letterbox(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(DatasetError, match="H×W×3"):
        letterbox(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="fmt"):
        scale_boxes_to_original(np.zeros((1, 4)), (1, 1), (0, 0), fmt="cxcy")
    with pytest.raises(ValueError, match="last dimension"):
        scale_boxes_to_original(np.zeros((1, 3)), (1, 1), (0, 0))
