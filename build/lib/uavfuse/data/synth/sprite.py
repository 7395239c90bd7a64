"""Rasterised drone sprite: coverage and premultiplied appearance on a small pixel patch.

A multirotor seen from a distance: a body ellipse, ``n`` arms (4 or 6) in the rotor plane, a motor at
each arm tip and a translucent rotor disc around it; the rotor plane is foreshortened vertically by
``squash`` (viewing elevation) and turned by ``yaw``. Dimensions in units of the span ``S`` (rotor tip
to rotor tip): rotor radius 0.15 S, arm length 0.35 S, arm thickness 0.07 S, motor radius 0.05 S, body
semi-axes 0.14 S x 0.09 S. Every part is centrally symmetric about the sprite centre (arms come in
opposite pairs), so a straight edge through the centre splits the coverage in half; the planner relies
on this to time entries into and exits from occluders and fields of view to the frame.

Rasterised analytically (NumPy, inside/outside tests of ellipses and round-ended bars) at
``ss x ss`` subpixel centres per pixel (``supersample``: 4 for small sprites down to 1 for sprites of
128 px and more), painter's order rotors, arms, motors, body (later parts replace earlier ones), then
box-averaged per pixel: area coverage up to the subpixel sampling. OpenCV's drawing functions are
not used because their thick lines and shifted ellipses are biased by half a subpixel, which breaks
the central symmetry above. Coverage is in [0, 1]; appearance is premultiplied by coverage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SUPERSAMPLE = ((16.0, 4), (48.0, 3), (128.0, 2))  # (span below, subpixels per axis); 1 above
ROTOR_R, ARM_LEN, ARM_THICK, MOTOR_R = 0.15, 0.35, 0.07, 0.05
BODY_HALF_W, BODY_HALF_H = 0.14, 0.09
MIN_PART_PX = 0.35  # thinnest arm / smallest motor radius, px (so tiny sprites keep their arms)


@dataclass(frozen=True)
class DroneShape:
    """Per-sequence sprite shape: number of arms (even) and vertical foreshortening in (0, 1]."""

    arms: int
    squash: float


@dataclass(frozen=True)
class SpritePatch:
    """Sprite on the pixel patch whose top-left pixel is ``(x0, y0)`` (may lie outside the image).

    ``coverage``: float32[h, w] in [0, 1]; ``value``: float32[h, w, C], premultiplied by coverage.
    """

    x0: int
    y0: int
    coverage: np.ndarray
    value: np.ndarray


def half_extents(span: float, squash: float) -> tuple[float, float]:
    """Half width and half height (px) bounding every part of the sprite of span ``span`` px at any yaw.

    ``span / 2`` and ``span / 2 * squash`` (rotor tips) unless the body or the minimum part sizes of a
    tiny sprite reach further."""
    motor, arm = max(MOTOR_R * span, MIN_PART_PX), max(ARM_THICK * span, MIN_PART_PX) / 2
    reach = ARM_LEN * span
    hu = max(0.5 * span, reach + max(motor, arm), BODY_HALF_W * span)
    hv = max(0.5 * span * squash, reach * squash + max(motor * max(squash, 0.6), arm), BODY_HALF_H * span)
    return hu, hv


def supersample(span: float) -> int:
    """Subpixels per pixel axis for a sprite of ``span`` px: fine for small sprites, 1 from 128 px."""
    return next((ss for limit, ss in SUPERSAMPLE if span < limit), 1)


def rasterize(
    center: tuple[float, float],
    span: float,
    yaw: float,
    shape: DroneShape,
    values: np.ndarray | None,
    rotor_alpha: float,
) -> SpritePatch:
    """Sprite of span ``span`` px centred at continuous pixel ``center`` = (x, y).

    ``values``: float[4, C] appearance of (body, arms, motors, rotors), e.g. RGB or thermal heat; with
    ``None`` only the coverage is drawn (``value`` is then an empty ``[h, w, 0]`` array).
    """
    channels = 0 if values is None else np.asarray(values).shape[1]
    hu, hv = half_extents(span, shape.squash)
    cx, cy = center
    x0, y0 = math.floor(cx - hu) - 1, math.floor(cy - hv) - 1
    w, h = math.ceil(cx + hu) + 1 - x0, math.ceil(cy + hv) + 1 - y0
    ss = supersample(span)
    xs = (x0 + (np.arange(w * ss, dtype=np.float32) + 0.5) / ss)[None, None, :]  # subpixel centres
    ys = (y0 + (np.arange(h * ss, dtype=np.float32) + 0.5) / ss)[None, :, None]
    s, c, n = span, shape.squash, shape.arms
    phis = yaw + 2 * math.pi * np.arange(n) / n
    tip_x = (cx + ARM_LEN * s * np.cos(phis)).astype(np.float32)[:, None, None]
    tip_y = (cy + ARM_LEN * s * c * np.sin(phis)).astype(np.float32)[:, None, None]
    motor = max(MOTOR_R * s, MIN_PART_PX)
    arm_r = max(ARM_THICK * s, MIN_PART_PX) / 2

    def ellipses(ex, ey, a, b):  # union of filled axis-aligned ellipses, bool[H, W]
        return ((((xs - ex) / np.float32(a)) ** 2 + ((ys - ey) / np.float32(b)) ** 2) <= 1.0).any(axis=0)

    rotors = ellipses(tip_x, tip_y, ROTOR_R * s, ROTOR_R * s * c)
    motors = ellipses(tip_x, tip_y, motor, motor * max(c, 0.6))
    body = ellipses(np.float32(cx), np.float32(cy), BODY_HALF_W * s, BODY_HALF_H * s)
    dx, dy = tip_x - np.float32(cx), tip_y - np.float32(cy)
    px, py = xs - np.float32(cx), ys - np.float32(cy)
    t = np.clip((px * dx + py * dy) / np.maximum(dx * dx + dy * dy, 1e-12), 0.0, 1.0)
    arms = (((px - t * dx) ** 2 + (py - t * dy) ** 2) <= arm_r * arm_r).any(axis=0)
    opaque = arms | motors | body
    cov = np.where(opaque, np.float32(1.0), np.where(rotors, np.float32(rotor_alpha), np.float32(0.0)))
    coverage = cov.reshape(h, ss, w, ss).sum(axis=(1, 3)) * np.float32(1.0 / (ss * ss))
    if not channels:
        return SpritePatch(x0, y0, coverage, np.zeros((h, w, 0), dtype=np.float32))
    v = np.asarray(values, dtype=np.float32)  # body, arms, motors, rotors
    val = np.where(rotors[..., None], v[3] * np.float32(rotor_alpha), np.float32(0.0))
    for mask, part in ((arms, 1), (motors, 2), (body, 0)):  # painter's order: later parts on top
        val = np.where(mask[..., None], v[part], val)
    return SpritePatch(
        x0, y0, coverage, val.reshape(h, ss, w, ss, channels).sum(axis=(1, 3)) * np.float32(1.0 / (ss * ss))
    )
