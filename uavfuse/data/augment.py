"""Training-time augmentation of one letterboxed frame and its boxes (YOLOv5 defaults + random crops).

Conventions: images are H×W×3 uint8 RGB; boxes are float64 [N, 4] ``xyxy`` in continuous pixel
coordinates of the image they belong to (pixel i covers [i, i + 1), x right, y down, origin at the
top-left corner — the convention of ``uavfuse.data.letterbox``). Every geometric step is an exact
affine map of those coordinates, applied identically to the image and to the boxes:

- ``random_affine``: YOLOv5's ``random_perspective`` restricted to its default non-zero terms,
  p' = s·(p − c) + c + t with c the image centre, s ~ U(1 − scale, 1 + scale),
  t ~ U(−translate, translate)·(W, H); output size = input size, border colour 114. cv2 places pixel
  centres at integer coordinates, so the matrix is converted to that convention before warping
  (``_to_cv2``), which keeps the image and the boxes aligned to sub-pixel accuracy.
- ``random_crop``: an integer-origin window (exact shift); with probability ``target_prob`` it is
  placed uniformly among the positions that contain the (visible part of the) target, else uniformly
  anywhere. A hard negative (probability ``crop_hard_prob`` per crop, in ``augment_train``) is instead
  centred on a pixel drawn with probability proportional to the frame's ``texture_map`` (skylines,
  building windows, cloud edges: where a small-target detector fires falsely), warped with the frame
  so the affine border adds no texture; it contains the target only by chance. A frame smaller than
  the crop is padded right/bottom with 114 first.
- ``hflip``: x ↦ W − x.
- ``hsv_jitter``: YOLOv5's HSV gains, r = 1 + U(−1, 1)·(h, s, v), applied through OpenCV's 8-bit HSV
  (hue in [0, 180), wrapping; saturation and value clipped to [0, 255]) with lookup tables.

Boxes are carried unclipped through all geometric steps and filtered once at the end
(``clip_and_filter``): clipped to the final image, and dropped when a side is < ``min_side`` (2 px)
or the clipped area is < ``min_area_frac`` (40 %) of the unclipped one, i.e. when less than 40 % of
the target is still visible in the network input. Written here rather than taken from a library
because no maintained dependency offers box-consistent detection augmentation without torchvision.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "BORDER_VALUE",
    "AugmentParams",
    "affine_matrix",
    "augment_train",
    "clip_and_filter",
    "crop_origin",
    "hflip",
    "hsv_jitter",
    "random_affine",
    "random_crop",
    "texture_map",
    "transform_boxes",
    "warp_affine",
]

BORDER_VALUE = 114
"""Grey fill of letterbox padding, affine borders and crop padding (YOLOv5's value)."""


@dataclass
class AugmentParams:
    """Training augmentation settings (YOLOv5 defaults); ``StreamDataConfig`` extends it, so these are the
    ``data.*`` keys and their one declaration."""

    hsv_h: float = 0.015
    """HSV hue gain (fraction)."""
    hsv_s: float = 0.7
    """HSV saturation gain (fraction)."""
    hsv_v: float = 0.4
    """HSV value gain (fraction)."""
    translate: float = 0.1
    """Random translation, ± fraction of the input width / height."""
    scale: float = 0.5
    """Random scale gain: s ~ U(1 − scale, 1 + scale)."""
    fliplr: float = 0.5
    """Probability of a left-right flip."""
    train_crop: int | None = None
    """Side of square random training crops of the letterboxed frame (CPU recipe: 96); None = full frames."""
    crop_target_prob: float = 0.8
    """Probability that a training crop is placed to contain the target (else anywhere)."""
    crop_hard_prob: float = 0.0
    """Share of all training crops that are hard negatives (centred on texture, module docs); the others
    contain the target with probability ``crop_target_prob``."""
    min_box_side: float = 2.0
    """Drop a target whose clipped box has a side below this many input pixels."""
    min_box_area_frac: float = 0.4
    """Drop a target when less than this fraction of its box area remains inside the image."""


def hsv_jitter(img: np.ndarray, gains: tuple[float, float, float], rng: np.random.Generator) -> np.ndarray:
    """Random hue/saturation/value gain (YOLOv5 ``augment_hsv``) of an RGB uint8 image; new array.

    Gains r = 1 + U(−1, 1)·gains; hue' = (hue·r_h) mod 180, sat' = clip(sat·r_s), val' = clip(val·r_v).
    Shape and dtype are kept; all-zero gains return a copy of the input.
    """
    gains_arr = np.asarray(gains, dtype=np.float64)
    r = rng.uniform(-1.0, 1.0, 3) * gains_arr + 1.0
    if not np.any(gains_arr):
        return img.copy()
    hue, sat, val = cv2.split(cv2.cvtColor(img, cv2.COLOR_RGB2HSV))
    x = np.arange(256, dtype=np.float64)
    lut_hue = np.mod(x * r[0], 180).astype(np.uint8)
    lut_sat = np.clip(x * r[1], 0, 255).astype(np.uint8)
    lut_val = np.clip(x * r[2], 0, 255).astype(np.uint8)
    hsv = cv2.merge((cv2.LUT(hue, lut_hue), cv2.LUT(sat, lut_sat), cv2.LUT(val, lut_val)))
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def affine_matrix(
    size_hw: tuple[int, int], translate: float, scale: float, rng: np.random.Generator
) -> np.ndarray:
    """Random 2×3 float64 matrix A (continuous pixel coordinates): p' = s·(p − c) + c + t, see module doc."""
    height, width = size_hw
    s = rng.uniform(1.0 - scale, 1.0 + scale)
    tx, ty = rng.uniform(-translate, translate, 2) * (width, height)
    cx, cy = width / 2.0, height / 2.0
    return np.array([[s, 0.0, cx - s * cx + tx], [0.0, s, cy - s * cy + ty]], dtype=np.float64)


def _to_cv2(matrix: np.ndarray) -> np.ndarray:
    """Same map in cv2's convention (pixel centres at integers): q' = A q + (b + A·½ − ½)."""
    out = matrix.copy()
    out[:, 2] += matrix[:, :2] @ np.array([0.5, 0.5]) - 0.5
    return out


def warp_affine(img: np.ndarray, matrix: np.ndarray, border: int = BORDER_VALUE) -> np.ndarray:
    """Warp ``img`` by the 2×3 continuous-coordinate ``matrix`` into an image of the same size (bilinear)."""
    height, width = img.shape[:2]
    return cv2.warpAffine(
        img,
        _to_cv2(matrix),
        dsize=(width, height),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(border, border, border),
    )


def transform_boxes(boxes: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Map xyxy boxes [N, 4] through a 2×3 affine map; the result is the hull of the four mapped corners
    (exact for the axis-aligned scale + translation used here)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    corners = boxes[:, [[0, 1], [2, 1], [0, 3], [2, 3]]]  # [N, 4, 2]
    mapped = corners @ matrix[:, :2].T + matrix[:, 2]
    return np.concatenate((mapped.min(axis=1), mapped.max(axis=1)), axis=1)


def random_affine(
    img: np.ndarray,
    boxes: np.ndarray,
    *,
    translate: float,
    scale: float,
    rng: np.random.Generator,
    border: int = BORDER_VALUE,
    texture: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Random scale + translation of image and xyxy boxes (boxes unclipped), and of ``texture`` (a float
    [H, W] map of the image, border 0) when given; identity when both are 0."""
    matrix = affine_matrix(img.shape[:2], translate, scale, rng)
    if translate == 0 and scale == 0:
        return img, np.asarray(boxes, dtype=np.float64).reshape(-1, 4), texture
    warped = None if texture is None else warp_affine(texture, matrix, border=0)
    return warp_affine(img, matrix, border), transform_boxes(boxes, matrix), warped


def hflip(img: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mirror left-right: image columns reversed, x ↦ W − x for the boxes."""
    width = img.shape[1]
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    flipped = np.stack((width - boxes[:, 2], boxes[:, 1], width - boxes[:, 0], boxes[:, 3]), axis=1)
    return cv2.flip(img, 1), flipped  # 50x faster than a contiguous copy of img[:, ::-1]


def clip_and_filter(
    boxes: np.ndarray, size_hw: tuple[int, int], min_side: float = 2.0, min_area_frac: float = 0.4
) -> np.ndarray:
    """Clip xyxy boxes [N, 4] to an H×W image and keep those with both clipped sides ≥ ``min_side`` px
    and clipped area ≥ ``min_area_frac`` × unclipped area. Returns float64 [M, 4], M ≤ N."""
    height, width = size_hw
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    clipped = np.clip(boxes, 0.0, [width, height, width, height])
    cw, ch = clipped[:, 2] - clipped[:, 0], clipped[:, 3] - clipped[:, 1]
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    keep = (cw >= min_side) & (ch >= min_side) & (cw * ch >= min_area_frac * area) & (area > 0)
    return clipped[keep]


def _axis_origin(lo_edge: float, hi_edge: float, extent: int, limit: int, rng: np.random.Generator) -> int:
    """Integer window start o ∈ [0, limit] with [o, o + extent] ⊇ [lo_edge, hi_edge] where possible
    (uniform among such o); for a box wider than the window, o is uniform among the windows inside it."""
    first, last = int(np.ceil(hi_edge - extent)), int(np.floor(lo_edge))
    if first > last:
        first, last = last, first
    first, last = min(max(first, 0), limit), min(max(last, 0), limit)
    return int(rng.integers(first, last + 1))


def texture_map(img: np.ndarray) -> np.ndarray:
    """float32 [H, W] local texture of an H×W×3 image: |∂x| + |∂y| of the channel mean (forward
    differences, 0 on the last row / column), box-filtered over 9×9 pixels; 0 on flat regions."""
    gray = img.astype(np.float32).mean(axis=2)
    grad = np.zeros_like(gray)
    grad[:, :-1] += np.abs(np.diff(gray, axis=1))
    grad[:-1, :] += np.abs(np.diff(gray, axis=0))
    return cv2.blur(grad, (9, 9))


def _weighted_centre(weights: np.ndarray, rng: np.random.Generator) -> tuple[int, int] | None:
    """(row, col) drawn with probability ∝ ``weights`` (one uniform draw); None (no draw) when all are 0."""
    cumulative = np.cumsum(weights, dtype=np.float64).ravel()
    if cumulative[-1] <= 0:
        return None
    u = rng.random()
    index = min(int(np.searchsorted(cumulative, u * cumulative[-1], side="right")), cumulative.size - 1)
    return divmod(index, weights.shape[1])


def crop_origin(
    size_hw: tuple[int, int],
    crop_hw: tuple[int, int],
    target: np.ndarray | None,
    rng: np.random.Generator,
    texture: np.ndarray | None = None,
) -> tuple[int, int]:
    """Top-left (y0, x0) of a crop_hw window in an image of size_hw (each side ≥ the crop's).

    ``target`` = one xyxy box inside the image: the window is uniform among the integer positions
    that contain it; None: centred (as far as the image allows) on a pixel drawn ∝ ``texture``
    (float [H, W] ≥ 0) when given and not all 0, else uniform among all positions.
    """
    height, width = size_hw
    crop_h, crop_w = crop_hw
    if target is None:
        centre = None if texture is None else _weighted_centre(texture, rng)
        if centre is not None:
            y0 = min(max(centre[0] - crop_h // 2, 0), height - crop_h)
            x0 = min(max(centre[1] - crop_w // 2, 0), width - crop_w)
            return int(y0), int(x0)
        return int(rng.integers(0, height - crop_h + 1)), int(rng.integers(0, width - crop_w + 1))
    x1, y1, x2, y2 = (float(v) for v in target)
    y0 = _axis_origin(y1, y2, crop_h, height - crop_h, rng)
    x0 = _axis_origin(x1, x2, crop_w, width - crop_w, rng)
    return y0, x0


def random_crop(
    img: np.ndarray,
    boxes: np.ndarray,
    crop_hw: tuple[int, int],
    *,
    target_prob: float,
    rng: np.random.Generator,
    border: int = BORDER_VALUE,
    texture: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """crop_hw window of ``img`` and the boxes shifted into it (unclipped).

    With probability ``target_prob`` (and a box at least partly visible) the window contains the
    visible part of one box chosen uniformly; otherwise it lies anywhere: centred on texture when
    ``texture`` (float [H, W] of ``img``) is given, see :func:`crop_origin`, else uniformly.
    """
    crop_h, crop_w = crop_hw
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    height, width = img.shape[:2]
    if height < crop_h or width < crop_w:
        img = cv2.copyMakeBorder(
            img,
            0,
            max(crop_h - height, 0),
            0,
            max(crop_w - width, 0),
            cv2.BORDER_CONSTANT,
            value=(border, border, border),
        )
        height, width = img.shape[:2]
    visible = np.clip(boxes, 0.0, [width, height, width, height])
    visible = visible[(visible[:, 2] > visible[:, 0]) & (visible[:, 3] > visible[:, 1])]
    want_target = rng.random() < target_prob
    target = visible[rng.integers(len(visible))] if want_target and len(visible) else None
    if texture is not None and texture.shape != (height, width):
        texture = np.pad(texture, ((0, height - texture.shape[0]), (0, width - texture.shape[1])))
    y0, x0 = crop_origin((height, width), crop_hw, target, rng, texture)
    window = np.ascontiguousarray(img[y0 : y0 + crop_h, x0 : x0 + crop_w])
    return window, boxes - np.array([x0, y0, x0, y0], dtype=np.float64)


def augment_train(
    img: np.ndarray, boxes: np.ndarray, params: AugmentParams, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Full training augmentation of a letterboxed frame: affine → crop (if set) → flip → HSV → filter.

    img H×W×3 uint8, boxes xyxy [N, 4] in its pixels. Returns (image uint8 [h, w, 3] with h = w =
    ``params.train_crop`` or (H, W), boxes float64 [M, 4] xyxy clipped to it, M ≤ N). All randomness comes
    from ``rng``, so one seed gives one result. A hard-negative crop (module docs) warps the frame's
    ``texture_map`` with the frame.
    """
    hard = params.train_crop is not None and rng.random() < params.crop_hard_prob
    img, boxes, texture = random_affine(
        img,
        boxes,
        translate=params.translate,
        scale=params.scale,
        rng=rng,
        texture=texture_map(img) if hard else None,
    )
    if params.train_crop is not None:
        crop = (params.train_crop, params.train_crop)
        target_prob = 0.0 if hard else params.crop_target_prob
        img, boxes = random_crop(img, boxes, crop, target_prob=target_prob, rng=rng, texture=texture)
    if rng.random() < params.fliplr:
        img, boxes = hflip(img, boxes)
    img = hsv_jitter(img, (params.hsv_h, params.hsv_s, params.hsv_v), rng)
    return img, clip_and_filter(boxes, img.shape[:2], params.min_box_side, params.min_box_area_frac)
