"""World and camera geometry of the synthetic rig.

World coordinates are those of a tangent plane one unit in front of the rig: ``u`` to the right,
``v`` up, ``v = 0`` on the horizon (one unit = 45 degrees at the centre). All cameras sit at the rig
(parallax is ignored: the scene is far away) with axes parallel to the rig axis, so each camera is
an axis-aligned affine map of the same world plane:

    x = W / 2 + f (u - u0),     y = H / 2 - f (v - v0)

with ``f`` in px per world unit and ``(u0, v0)`` the camera's optical axis. Pixel ``(i, j)`` covers
``[i, i + 1) x [j, j + 1)`` in these continuous coordinates (its centre is ``(i + 0.5, j + 0.5)``), so an
integer box ``[x, y, w, h]`` covers pixel columns ``x .. x + w - 1`` and rows ``y .. y + h - 1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uavfuse.data.synth.config import CameraConfig, SynthConfig


@dataclass(frozen=True)
class Rect:
    """Axis-aligned world rectangle ``[u_lo, u_hi] x [v_lo, v_hi]`` (closed); empty if lo > hi."""

    u_lo: float
    u_hi: float
    v_lo: float
    v_hi: float

    @property
    def empty(self) -> bool:
        return self.u_lo > self.u_hi or self.v_lo > self.v_hi

    @property
    def width(self) -> float:
        return self.u_hi - self.u_lo

    @property
    def height(self) -> float:
        return self.v_hi - self.v_lo

    def shrink(self, du: float, dv: float) -> Rect:
        return Rect(self.u_lo + du, self.u_hi - du, self.v_lo + dv, self.v_hi - dv)

    def intersect(self, other: Rect) -> Rect:
        return Rect(
            max(self.u_lo, other.u_lo),
            min(self.u_hi, other.u_hi),
            max(self.v_lo, other.v_lo),
            min(self.v_hi, other.v_hi),
        )

    def replace(self, **kwargs: float) -> Rect:
        values = {"u_lo": self.u_lo, "u_hi": self.u_hi, "v_lo": self.v_lo, "v_hi": self.v_hi, **kwargs}
        return Rect(**values)

    def contains(self, p: np.ndarray) -> bool:
        return bool(self.u_lo <= p[0] <= self.u_hi and self.v_lo <= p[1] <= self.v_hi)

    def clip(self, p: np.ndarray) -> np.ndarray:
        return np.array([min(max(p[0], self.u_lo), self.u_hi), min(max(p[1], self.v_lo), self.v_hi)])


@dataclass(frozen=True)
class Camera:
    """One camera of one sequence: image size, focal length (px per world unit) and optical axis."""

    width: int
    height: int
    f: float
    u0: float
    v0: float

    @property
    def diag(self) -> float:
        return math.hypot(self.width, self.height)

    @property
    def rect(self) -> Rect:
        """World rectangle seen by the full image."""
        hw, hh = self.width / (2 * self.f), self.height / (2 * self.f)
        return Rect(self.u0 - hw, self.u0 + hw, self.v0 - hh, self.v0 + hh)

    def to_px(self, uv: np.ndarray) -> np.ndarray:
        """World points ``[..., 2]`` (u, v) -> continuous pixel coordinates ``[..., 2]`` (x, y)."""
        uv = np.asarray(uv, dtype=np.float64)
        x = self.width / 2 + self.f * (uv[..., 0] - self.u0)
        y = self.height / 2 - self.f * (uv[..., 1] - self.v0)
        return np.stack([x, y], axis=-1)

    def column_u(self) -> np.ndarray:
        """World ``u`` of each pixel column centre, ``float64[W]``."""
        return self.u0 + (np.arange(self.width) + 0.5 - self.width / 2) / self.f

    def row_v(self) -> np.ndarray:
        """World ``v`` of each pixel row centre, ``float64[H]`` (top row first)."""
        return self.v0 - (np.arange(self.height) + 0.5 - self.height / 2) / self.f


def _focal(cam: CameraConfig, rng: np.random.Generator) -> float:
    hfov = math.radians(cam.hfov_deg) * (1.0 + rng.uniform(-cam.hfov_jitter, cam.hfov_jitter))
    return (cam.width / 2) / math.tan(hfov / 2)


def _offset(cam: CameraConfig, rng: np.random.Generator) -> tuple[float, float]:
    jitter = rng.uniform(-cam.offset_jitter_deg, cam.offset_jitter_deg, size=2)
    right, up = (math.radians(a + j) for a, j in zip(cam.offset_deg, jitter, strict=True))
    return math.tan(right), math.tan(up)


def sample_rig(cfg: SynthConfig, rng: np.random.Generator) -> dict[str, Camera]:
    """Both cameras of one sequence. The rig is aimed so the horizon lands at ``scene.horizon`` x H
    of the visible image; each camera's field of view and axis offset are jittered per sequence."""
    f_vis, f_ir = _focal(cfg.visible, rng), _focal(cfg.infrared, rng)
    (du_vis, dv_vis), (du_ir, dv_ir) = _offset(cfg.visible, rng), _offset(cfg.infrared, rng)
    horizon_row = rng.uniform(*cfg.scene.horizon) * cfg.visible.height
    v0_vis = (horizon_row - cfg.visible.height / 2) / f_vis  # y(v = 0) = H/2 + f v0
    rig_u, rig_v = -du_vis, v0_vis - dv_vis
    return {
        "visible": Camera(cfg.visible.width, cfg.visible.height, f_vis, rig_u + du_vis, v0_vis),
        "infrared": Camera(cfg.infrared.width, cfg.infrared.height, f_ir, rig_u + du_ir, rig_v + dv_ir),
    }
