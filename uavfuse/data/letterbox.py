"""Letterbox resize (YOLOv5 style) and its exact inverse for boxes and box variances.

``letterbox`` scales an image by r = min(H'/H, W'/W) into ``new_shape`` = (H', W'), keeping the
aspect ratio, and pads the rest with a constant colour, split evenly (the odd pixel goes right or
bottom, as the reference). Unlike the reference, which returns the nominal r and the float
half-padding, it returns what was actually applied: the per-axis scale of the rounded resized size
(``ratio = (new_w / W, new_h / H)``) and the integer left/top padding in pixels. With cv2's
pixel-area convention (pixel i covers [i, i + 1)), a point x of the original maps to
``x·ratio_w + pad_w``, so ``scale_boxes_to_original`` inverts the mapping exactly (the reference's
inverse is off by up to half a pixel whenever the padding is odd).

Coordinates: continuous pixel coordinates, x right, y down, origin at the top-left image corner.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import cv2
import numpy as np
import torch
from torch import Tensor

from uavfuse.errors import DatasetError

__all__ = [
    "LetterboxGeometry",
    "letterbox",
    "letterbox_geometry",
    "resize_to_fit",
    "scale_boxes_to_input",
    "scale_boxes_to_original",
    "scale_variances_to_original",
]


class LetterboxGeometry(NamedTuple):
    """Where a W×H frame lands in the network input: ``size`` (w, h) of the resized frame, ``ratio``
    (w / W, h / H), ``pad`` (left, top) and ``border`` (total padding along x, y) in input pixels."""

    size: tuple[int, int]
    ratio: tuple[float, float]
    pad: tuple[int, int]
    border: tuple[int, int]


def letterbox_geometry(
    frame_wh: tuple[int, int], new_shape: int | tuple[int, int], stride: int = 32, auto: bool = False
) -> LetterboxGeometry:
    """The geometry :func:`letterbox` applies to a frame of ``frame_wh`` = (W, H) for ``new_shape``
    (H', W'): r = min(H'/H, W'/W), size = (round(W·r), round(H·r)) (at least 1), the padding split
    evenly (the odd pixel right / bottom); ``auto`` pads only up to the next multiple of ``stride``."""
    width, height = (int(v) for v in frame_wh)
    if height <= 0 or width <= 0:
        raise DatasetError(f"letterbox got an empty image of size {width}x{height}")
    out_h, out_w = (new_shape, new_shape) if isinstance(new_shape, int) else new_shape
    if out_h <= 0 or out_w <= 0:
        raise ValueError(f"letterbox new_shape must be positive, got {new_shape}")
    r = min(out_h / height, out_w / width)
    new_w, new_h = max(1, round(width * r)), max(1, round(height * r))
    pad_w, pad_h = out_w - new_w, out_h - new_h
    if auto:
        pad_w, pad_h = pad_w % stride, pad_h % stride
    return LetterboxGeometry(
        (new_w, new_h), (new_w / width, new_h / height), (pad_w // 2, pad_h // 2), (pad_w, pad_h)
    )


def _check_image(img: np.ndarray) -> None:
    if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        desc = (
            f"{img.dtype} array of shape {img.shape}" if isinstance(img, np.ndarray) else type(img).__name__
        )
        raise DatasetError(f"letterbox needs an H×W×3 uint8 image, got a {desc}")


def resize_to_fit(img: np.ndarray, new_shape: int | tuple[int, int]) -> np.ndarray:
    """The resize step of :func:`letterbox` alone: ``img`` (H×W×3 uint8) scaled to the geometry's
    ``size`` (cv2.INTER_LINEAR; the array itself when the size is unchanged), unpadded."""
    _check_image(img)
    new_w, new_h = letterbox_geometry(img.shape[1::-1], new_shape).size
    if (new_w, new_h) == img.shape[1::-1]:
        return img
    return cv2.resize(img, (new_w, new_h), interpolation=cv2.INTER_LINEAR)


def letterbox(
    img: np.ndarray,
    new_shape: int | tuple[int, int] = (640, 640),
    stride: int = 32,
    auto: bool = False,
    color: int | tuple[int, int, int] = 114,
) -> tuple[np.ndarray, tuple[float, float], tuple[int, int]]:
    """Resize ``img`` (H×W×3 uint8) into ``new_shape`` (H', W') with constant padding.

    auto=True pads only up to the next multiple of ``stride`` (minimum rectangle), so the output is
    smaller than ``new_shape``. Returns (image uint8 [H', W', 3], ratio (r_w, r_h), pad (left, top)).
    Resizing uses cv2.INTER_LINEAR; no resize happens when the size is unchanged.
    """
    _check_image(img)
    geometry = letterbox_geometry(img.shape[1::-1], new_shape, stride, auto)
    if geometry.size != img.shape[1::-1]:
        img = cv2.resize(img, geometry.size, interpolation=cv2.INTER_LINEAR)
    (left, top), (pad_w, pad_h) = geometry.pad, geometry.border
    fill = (color,) * 3 if isinstance(color, int) else tuple(color)
    img = cv2.copyMakeBorder(
        img, top, pad_h - top, left, pad_w - left, cv2.BORDER_CONSTANT, value=tuple(int(c) for c in fill)
    )
    return img, geometry.ratio, geometry.pad


def _as_pairs(value: Sequence[float] | Tensor | np.ndarray, like: Tensor) -> tuple[Tensor, Tensor]:
    """(x, y) pairs → two tensors broadcastable against ``like[..., 0]`` (scalar pair or [..., 2])."""
    v = torch.as_tensor(value, dtype=like.dtype, device=like.device)
    if v.shape[-1:] != (2,):
        raise ValueError(
            f"ratio/pad must be (x, y) pairs with a last dimension of 2, got shape {tuple(v.shape)}"
        )
    pad_dims = like.ndim - 1 - (v.ndim - 1)
    v = v.reshape(*v.shape[:-1], *([1] * max(pad_dims, 0)), 2)
    return v[..., 0], v[..., 1]


def _affine(
    boxes: Tensor | np.ndarray,
    ratio: Sequence[float] | Tensor | np.ndarray,
    pad: Sequence[float] | Tensor | np.ndarray,
    fmt: str,
    inverse: bool,
) -> tuple[Tensor, bool]:
    """x ↦ x·r + pad (or its inverse) on boxes [..., 4]; sizes scale by r only."""
    if fmt not in ("xyxy", "xywh"):
        raise ValueError(f"fmt must be 'xyxy' or 'xywh', got {fmt!r}")
    is_numpy = isinstance(boxes, np.ndarray)
    b = torch.as_tensor(boxes)
    if not b.is_floating_point():
        b = b.double() if is_numpy else b.float()
    if b.shape[-1:] != (4,):
        raise ValueError(f"boxes must have a last dimension of 4, got shape {tuple(b.shape)}")
    rw, rh = _as_pairs(ratio, b)
    pw, ph = _as_pairs(pad, b)
    if inverse:
        x0, y0 = (b[..., 0] - pw) / rw, (b[..., 1] - ph) / rh
        x1, y1 = (
            ((b[..., 2] - pw) / rw, (b[..., 3] - ph) / rh)
            if fmt == "xyxy"
            else (b[..., 2] / rw, b[..., 3] / rh)
        )
    else:
        x0, y0 = b[..., 0] * rw + pw, b[..., 1] * rh + ph
        x1, y1 = (
            (b[..., 2] * rw + pw, b[..., 3] * rh + ph) if fmt == "xyxy" else (b[..., 2] * rw, b[..., 3] * rh)
        )
    return torch.stack((x0, y0, x1, y1), -1), is_numpy


def scale_boxes_to_input(
    boxes: Tensor | np.ndarray,
    ratio: Sequence[float] | Tensor | np.ndarray,
    pad: Sequence[float] | Tensor | np.ndarray,
    *,
    fmt: str = "xyxy",
) -> Tensor | np.ndarray:
    """Map boxes [..., 4] from original-image pixels into the letterboxed input: x ↦ x·r_w + pad_w,
    y ↦ y·r_h + pad_h, sizes times (r_w, r_h). Arguments and return type as
    ``scale_boxes_to_original`` (no clipping)."""
    out, is_numpy = _affine(boxes, ratio, pad, fmt, inverse=False)
    return out.numpy() if is_numpy else out


def scale_boxes_to_original(
    boxes: Tensor | np.ndarray,
    ratio: Sequence[float] | Tensor | np.ndarray,
    pad: Sequence[float] | Tensor | np.ndarray,
    orig_shape: tuple[int, int] | None = None,
    *,
    fmt: str = "xyxy",
) -> Tensor | np.ndarray:
    """Map boxes [..., 4] from letterboxed-input pixels back to original-image pixels.

    Exact inverse of ``letterbox`` (and of ``scale_boxes_to_input``): x ↦ (x − pad_w) / r_w,
    y ↦ (y − pad_h) / r_h, widths and heights divided by (r_w, r_h). ``fmt`` is "xyxy" or "xywh"
    (kept on output). ratio/pad are (x, y) pairs, either one pair or per-batch [B, 2] whose B
    matches the first box dimension. ``orig_shape`` (H, W), when given, clips the boxes to the
    image (as the reference's ``scale_boxes``). Returns the input's type (numpy in → numpy out);
    integer input becomes float64 (numpy) or float32 (torch).
    """
    out, is_numpy = _affine(boxes, ratio, pad, fmt, inverse=True)
    if orig_shape is not None:
        height, width = orig_shape
        xyxy = (
            out
            if fmt == "xyxy"
            else torch.cat((out[..., :2] - out[..., 2:] / 2, out[..., :2] + out[..., 2:] / 2), -1)
        )
        limits = torch.tensor((width, height, width, height), dtype=out.dtype, device=out.device)
        xyxy = torch.minimum(xyxy.clamp(min=0), limits)
        out = (
            xyxy
            if fmt == "xyxy"
            else torch.cat(((xyxy[..., :2] + xyxy[..., 2:]) / 2, xyxy[..., 2:] - xyxy[..., :2]), -1)
        )
    return out.numpy() if is_numpy else out


def scale_variances_to_original(
    var_xywh: Tensor | np.ndarray, ratio: Sequence[float] | Tensor | np.ndarray
) -> Tensor | np.ndarray:
    """Per-coordinate box variances [..., 4] (x, y, w, h; input pixels²) → original pixels²:
    divided by (r_w², r_h², r_w², r_h²). ratio as in ``scale_boxes_to_original``."""
    is_numpy = isinstance(var_xywh, np.ndarray)
    v = torch.as_tensor(var_xywh)
    if not v.is_floating_point():
        v = v.double() if is_numpy else v.float()
    if v.shape[-1:] != (4,):
        raise ValueError(f"variances must have a last dimension of 4, got shape {tuple(v.shape)}")
    rw, rh = _as_pairs(ratio, v)
    out = torch.stack((v[..., 0] / rw**2, v[..., 1] / rh**2, v[..., 2] / rw**2, v[..., 3] / rh**2), -1)
    return out.numpy() if is_numpy else out
