"""The world behind (and in front of) the target: sky, clouds, skyline, birds and occluders.

``sample_scene`` draws one sequence's scene in world coordinates (``geometry``), so both cameras see
the same clouds, buildings and birds at their own positions and scales. ``static_layers`` evaluates
the time-invariant part on one camera's pixel grid, vectorised over the whole image; clouds drift
with the wind and are resampled per frame from a wider canvas (``CloudCanvas``). Occluder coverage
(``occluder_alpha``) is exact box-filtered area coverage of the occluder rectangles plus analytic
cloud puffs above a cloud bank's base, and is shared by the labels and the renderer.

Appearance is in 8-bit units: RGB colours for the visible camera and gray levels for the thermal one
(cool sky warming towards the horizon, warmer clouds, warm buildings and trees).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from uavfuse.data.synth.config import SynthConfig
from uavfuse.data.synth.geometry import Camera, Rect
from uavfuse.data.synth.trajectory import Occluder, Trajectory

# (zenith, horizon) RGB of clear, hazy and dusk skies; overcast is drawn separately
_SKIES = (
    ((60, 120, 200), (170, 200, 230)),
    ((115, 155, 205), (200, 210, 222)),
    ((75, 95, 150), (225, 170, 125)),
)
_SKY_WEIGHTS = (0.6, 0.3, 0.1)
_OVERCAST = ((148, 153, 163), (188, 192, 198))
_TREE_RGB = (38, 62, 36)
_GROUND_RGB = (62, 66, 52)
_WINDOW = (0.008, 0.011)  # window pitch (u, v) in world units
_PUFF_SIGMA = 3.0  # puffs are evaluated within this many standard deviations


@dataclass(frozen=True)
class Puffs:
    """Gaussian cloud puffs: float64[N, 5] rows (u, v, sigma_u, sigma_v, optical depth)."""

    rows: np.ndarray

    def alpha(self, cam: Camera, width: int, height: int, x_shift: float = 0.0) -> np.ndarray:
        """Opacity ``1 - exp(-sum depth * gaussian)`` on a ``height x width`` grid of ``cam``'s pixel
        size whose column 0 sits at camera column ``-x_shift``; float32[height, width]."""
        depth = np.zeros((height, width), dtype=np.float32)
        for u, v, su, sv, tau in self.rows:
            cx, cy = cam.to_px(np.array([u, v]))
            cx += x_shift
            rx, ry = su * cam.f, sv * cam.f
            x0, x1 = (
                max(0, math.floor(cx - _PUFF_SIGMA * rx)),
                min(width, math.ceil(cx + _PUFF_SIGMA * rx) + 1),
            )
            y0, y1 = (
                max(0, math.floor(cy - _PUFF_SIGMA * ry)),
                min(height, math.ceil(cy + _PUFF_SIGMA * ry) + 1),
            )
            if x0 >= x1 or y0 >= y1:
                continue
            gx = np.exp(-0.5 * ((np.arange(x0, x1) + 0.5 - cx) / rx) ** 2)
            gy = np.exp(-0.5 * ((np.arange(y0, y1) + 0.5 - cy) / ry) ** 2)
            depth[y0:y1, x0:x1] += np.float32(tau) * np.outer(gy, gx).astype(np.float32)
        return 1.0 - np.exp(-depth)


@dataclass(frozen=True)
class Birds:
    """Birds flying across: world position per frame float64[T, B, 2], size (world) float64[B],
    flap period (frames) float64[B], RGB gray float64[B], thermal contrast float64[B]."""

    position: np.ndarray
    size: np.ndarray
    flap_period: np.ndarray
    gray: np.ndarray
    heat: np.ndarray


@dataclass(frozen=True)
class Scene:
    """One sequence's world. Skyline heights are sampled on ``skyline_u`` (world u, uniform grid)."""

    sky_zenith: np.ndarray  # float64[3] RGB
    sky_horizon: np.ndarray  # float64[3] RGB
    sky_scale: float  # world v at which the zenith colour is reached
    ir_sky: float
    ir_horizon_warming: float
    clouds: Puffs
    cloud_rgb: np.ndarray  # float64[3]
    ir_cloud_warming: float
    wind: float  # cloud drift, world u per frame
    skyline_u: np.ndarray  # float64[G]
    skyline_h: np.ndarray  # float64[G] height above the horizon
    skyline_material: np.ndarray  # int64[G]: -1 tree, k >= 0 building k
    building_rgb: np.ndarray  # float64[K, 3]
    building_ir: np.ndarray  # float64[K]
    tree_ir: float
    haze: float  # skyline colour mixed towards the horizon sky by this share
    occluders: tuple[Occluder, ...]  # at most one (a sequence has at most one occlusion event)
    occluder_puffs: Puffs  # decoration of cloud banks (above their base only)
    tower_rgb: np.ndarray
    tower_ir: float
    birds: Birds


def _union(cams: dict[str, Camera]) -> Rect:
    rects = [cam.rect for cam in cams.values()]
    return Rect(
        min(r.u_lo for r in rects),
        max(r.u_hi for r in rects),
        min(r.v_lo for r in rects),
        max(r.v_hi for r in rects),
    )


def _sky(cfg: SynthConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, bool]:
    overcast = rng.random() < cfg.scene.overcast_share
    pick = int(rng.choice(len(_SKIES), p=_SKY_WEIGHTS))
    jitter = rng.uniform(-12, 12, size=(2, 3))
    zenith, horizon = _OVERCAST if overcast else _SKIES[pick]
    return (
        np.clip(np.array(zenith) + jitter[0], 0, 255),
        np.clip(np.array(horizon) + jitter[1], 0, 255),
        overcast,
    )


def _cloud_puffs(cfg: SynthConfig, cams, n: int, wind: float, overcast: bool, rng) -> Puffs:
    vis = cams["visible"]
    width_world = vis.width / vis.f
    area = _union(cams)
    drift = abs(wind) * n
    lo, hi = cfg.scene.clouds
    count = int(rng.integers(lo, hi + 1)) + (3 if overcast else 0)
    rows = []
    for _ in range(count):
        w = rng.uniform(*cfg.scene.cloud_width) * width_world
        h = w * rng.uniform(0.15, 0.4)
        cu = rng.uniform(area.u_lo - drift - w / 2, area.u_hi + drift + w / 2)
        cv = rng.uniform(max(0.02, area.v_lo), area.v_hi + h / 2)
        opacity = min(0.97, rng.uniform(*cfg.scene.cloud_opacity) * (1.2 if overcast else 1.0))
        k = int(rng.integers(4, 11))
        su = rng.uniform(0.12, 0.3, size=k) * w
        rows.append(
            np.stack(
                [
                    cu + rng.uniform(-0.4, 0.4, size=k) * w,
                    cv + rng.uniform(-0.3, 0.5, size=k) * h,
                    su,
                    su * rng.uniform(0.35, 0.7, size=k),
                    -math.log(1 - opacity) * rng.uniform(0.6, 1.4, size=k),
                ],
                axis=1,
            )
        )
    return Puffs(np.concatenate(rows) if rows else np.zeros((0, 5)))


def _skyline(cfg: SynthConfig, cams, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Height profile on a grid over all cameras: blocks of buildings and noisy treelines."""
    vis = cams["visible"]
    s = cfg.scene
    unit_h, unit_w = vis.height / vis.f, vis.width / vis.f
    area = _union(cams)
    du = 0.5 / max(cam.f for cam in cams.values())
    grid = np.arange(area.u_lo - 0.05, area.u_hi + 0.05, du)
    heights = np.zeros_like(grid)
    material = np.full(grid.shape, -1, dtype=np.int64)
    i, buildings = 0, 0
    while i < grid.size:
        if rng.random() < s.tree_share:
            cells = max(1, int(rng.uniform(2, 5) * np.mean(s.building_width) * unit_w / du))
            base = rng.uniform(0.3, 0.6) * s.skyline_height[1] * unit_h
            crown = max(1.0, 0.01 * unit_w / du)
            noise = cv2.GaussianBlur(rng.standard_normal((1, cells + 8)), (0, 0), sigmaX=crown)[
                0, 4 : 4 + cells
            ]
            noise /= max(float(np.abs(noise).max()), 1e-9)
            seg = base * (1.0 + 0.35 * noise[: min(cells, grid.size - i)])
            heights[i : i + seg.size] = np.maximum(seg, 0.0)
            material[i : i + seg.size] = -1
            i += seg.size
        else:
            cells = max(1, int(rng.uniform(*s.building_width) * unit_w / du))
            height = rng.uniform(*s.skyline_height) * unit_h
            end = min(grid.size, i + cells)
            heights[i:end] = height
            material[i:end] = buildings
            buildings += 1
            i = end
    return grid, heights, material, buildings


def _birds(cfg: SynthConfig, cams, n: int, cap: float, rng) -> Birds:
    lo, hi = cfg.scene.birds
    count = int(rng.integers(lo, hi + 1))
    area = _union(cams).replace(v_lo=0.02)
    start = np.stack(
        [rng.uniform(area.u_lo, area.u_hi, count), rng.uniform(area.v_lo, area.v_hi, count)], axis=1
    )
    heading = rng.uniform(-0.5, 0.5, count) + np.where(rng.random(count) < 0.5, 0.0, math.pi)
    speed = rng.uniform(*cfg.scene.bird_speed, size=count) * cap
    velocity = np.stack([np.cos(heading), np.sin(heading)], axis=1) * speed[:, None]
    wobble_amp = rng.uniform(0.0, 3.0, count) * speed
    wobble_period = rng.uniform(10.0, 30.0, count)
    t = np.arange(n, dtype=np.float64)[:, None]
    position = start[None] + t[..., None] * velocity[None]
    position[..., 1] += wobble_amp * np.sin(2 * math.pi * t / wobble_period)
    size = rng.uniform(*cfg.scene.bird_size_px, size=count) / cams["visible"].f
    return Birds(
        position,
        size,
        rng.uniform(3.0, 7.0, count),
        rng.uniform(20.0, 70.0, count),
        rng.uniform(*cfg.thermal.bird_delta, size=count),
    )


def _bank_puffs(occluders: tuple[Occluder, ...], rng) -> Puffs:
    """Puffy tops and flanks for cloud banks (the base stays flat: the puffs are clipped to it)."""
    rows = []
    for occ in occluders:
        if occ.kind != "cloud":
            continue
        width = occ.u_hi - occ.u_lo + 2 * occ.fade
        k = int(rng.integers(6, 12))
        su = rng.uniform(0.12, 0.3, size=k) * width
        rows.append(
            np.stack(
                [
                    rng.uniform(occ.u_lo - occ.fade, occ.u_hi + occ.fade, k),
                    occ.edge_v + rng.uniform(0.0, 0.6, k) * width,
                    su,
                    su * rng.uniform(0.5, 0.9, k),
                    rng.uniform(1.0, 3.0, k),
                ],
                axis=1,
            )
        )
    return Puffs(np.concatenate(rows) if rows else np.zeros((0, 5)))


def sample_scene(
    cfg: SynthConfig, cams: dict[str, Camera], n: int, traj: Trajectory, cap: float, rng
) -> Scene:
    """Draw the world of one sequence (``cap``: the target's cap speed, world units per frame)."""
    zenith, horizon, overcast = _sky(cfg, rng)
    vis = cams["visible"]
    wind = rng.uniform(-cfg.scene.wind_px, cfg.scene.wind_px) / vis.f
    clouds = _cloud_puffs(cfg, cams, n, wind, overcast, rng)
    grid, heights, material, n_buildings = _skyline(cfg, cams, rng)
    rows = max(n_buildings, 1)  # a treeline-only skyline still indexes row 0
    gray = rng.uniform(70, 170, size=(rows, 1))
    tint = rng.uniform(-15, 15, size=(rows, 3))
    th = cfg.thermal
    return Scene(
        sky_zenith=zenith,
        sky_horizon=horizon,
        sky_scale=rng.uniform(0.3, 0.8),
        ir_sky=rng.uniform(*th.sky),
        ir_horizon_warming=rng.uniform(*th.horizon_warming),
        clouds=clouds,
        cloud_rgb=np.clip(np.array([238.0, 240.0, 244.0]) - rng.uniform(0, 40), 0, 255),
        ir_cloud_warming=rng.uniform(*th.cloud_warming),
        wind=wind,
        skyline_u=grid,
        skyline_h=heights,
        skyline_material=material,
        building_rgb=np.clip(gray + tint, 0, 255),
        building_ir=rng.uniform(*th.building, size=rows),
        tree_ir=rng.uniform(*th.tree),
        haze=rng.uniform(0.1, 0.35),
        occluders=traj.occluders,
        occluder_puffs=_bank_puffs(traj.occluders, rng),
        tower_rgb=np.clip(rng.uniform(60, 150) + rng.uniform(-15, 15, size=3), 0, 255),
        tower_ir=rng.uniform(*th.building),
        birds=_birds(cfg, cams, n, cap, rng),
    )


def _box_coverage(lo: float, hi: float, size: int) -> np.ndarray:
    """Share of each pixel ``[i, i + 1)``, i < size, inside the interval ``[lo, hi)`` (px)."""
    edges = np.arange(size, dtype=np.float64)
    return np.clip(np.minimum(edges + 1, hi) - np.maximum(edges, lo), 0.0, 1.0)


def occluder_alpha(scene: Scene, cam: Camera) -> np.ndarray | None:
    """Coverage of all occluders in ``cam``, float32[H, W] in [0, 1], or None when there are none."""
    if not scene.occluders:
        return None
    alpha = np.zeros((cam.height, cam.width), dtype=np.float32)
    for occ in scene.occluders:
        (x_lo, y_edge), (x_hi, _) = cam.to_px(np.array([[occ.u_lo, occ.edge_v], [occ.u_hi, occ.edge_v]]))
        cols = _box_coverage(x_lo, x_hi, cam.width)
        if occ.fade > 0:  # linear falloff beyond the opaque core, at column centres
            x = np.arange(cam.width) + 0.5
            outside = np.maximum(np.maximum(x_lo - x, x - x_hi), 0.0)
            cols = np.maximum(cols, np.clip(1.0 - outside / (occ.fade * cam.f), 0.0, 1.0))
        if occ.kind == "tower":  # from the roof down to the ground
            rows = _box_coverage(y_edge, math.inf, cam.height)
        else:  # from the base up beyond the view
            rows = _box_coverage(-math.inf, y_edge, cam.height)
        alpha = np.maximum(alpha, np.outer(rows, cols).astype(np.float32))
    if scene.occluder_puffs.rows.size:
        above = _box_coverage(-math.inf, cam.to_px(np.array([0.0, scene.occluders[0].edge_v]))[1], cam.height)
        puffs = scene.occluder_puffs.alpha(cam, cam.width, cam.height) * above[:, None].astype(np.float32)
        alpha = np.maximum(alpha, puffs)
    return alpha


@dataclass(frozen=True)
class StaticLayers:
    """Time-invariant layers of one camera, float32; RGB ``[H, W, 3]`` or thermal ``[H, W, 1]``
    (``cloud_value`` of RGB is one colour ``[1, 1, 3]``).

    Composition per frame: ``sky`` -> clouds (``cloud_value`` at the canvas opacity) -> skyline
    (``skyline`` at ``skyline_alpha``) -> birds, target -> occluders (``occluder`` at
    ``occluder_alpha``).
    """

    sky: np.ndarray
    cloud_value: np.ndarray
    skyline_alpha: np.ndarray  # [H, W, 1]
    skyline: np.ndarray
    occluder_alpha: np.ndarray | None  # [H, W, 1]
    occluder: np.ndarray | None


def _smooth_noise(rng, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Zero-mean, unit-peak smooth noise (blurred white noise), float32; wide blurs are made at a
    reduced resolution and resized up (bilinear), which is the same field up to interpolation."""
    step = max(1, int(sigma // 2))
    small = (max(2, -(-shape[0] // step)), max(2, -(-shape[1] // step)))
    noise = cv2.GaussianBlur(
        rng.standard_normal(small).astype(np.float32), (0, 0), sigmaX=max(sigma / step, 0.5)
    )
    if step > 1:
        noise = cv2.resize(noise, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)
    return noise / max(float(np.abs(noise).max()), 1e-6)


def static_layers(scene: Scene, cam: Camera, thermal: bool, rng) -> StaticLayers:
    """Evaluate the static scene on ``cam``'s pixel grid (RGB or thermal); ``rng`` adds texture."""
    u = cam.column_u()[None, :]
    v = cam.row_v()[:, None]
    t_sky = np.clip(v / scene.sky_scale, 0.0, 1.0)
    idx = np.clip(
        np.rint((cam.column_u() - scene.skyline_u[0]) / (scene.skyline_u[1] - scene.skyline_u[0])),
        0,
        scene.skyline_u.size - 1,
    ).astype(np.int64)
    height, material = scene.skyline_h[idx][None, :], scene.skyline_material[idx]
    sky_alpha = np.clip((height - v) * cam.f + 0.5, 0.0, 1.0)
    window_u = ((u - scene.skyline_u[0]) / _WINDOW[0]) % 1.0
    window_v = (v / _WINDOW[1]) % 1.0
    window = ((window_u > 0.3) & (window_u < 0.7) & (window_v > 0.3) & (window_v < 0.75)).astype(np.float32)
    window *= (v < height - 0.5 * _WINDOW[1]) & (v > 0)
    is_tree = (material < 0)[None, :]
    texture = _smooth_noise(rng, (cam.height, cam.width), 1.2)
    ground = v < 0
    occ_alpha = occluder_alpha(scene, cam)
    bank = bool(scene.occluders) and scene.occluders[0].kind == "cloud"
    if thermal:
        sky = np.broadcast_to(
            scene.ir_sky + scene.ir_horizon_warming * (1.0 - np.sqrt(t_sky)), (cam.height, cam.width)
        )
        building = scene.building_ir[np.maximum(material, 0)][None, :] - 12.0 * window
        skyline = np.where(is_tree, scene.tree_ir + 8.0 * texture, building)
        skyline = np.where(ground, scene.tree_ir + 10.0 + 6.0 * texture, skyline)
        cloud = sky + scene.ir_cloud_warming
        occluder = sky + 1.3 * scene.ir_cloud_warming if bank else scene.tower_ir - 12.0 * window
        sky, skyline, cloud, occluder = (x[..., None] for x in (sky, skyline, cloud, occluder))
    else:
        sky = scene.sky_horizon + (scene.sky_zenith - scene.sky_horizon) * (t_sky**0.7)[..., None]
        sky = np.broadcast_to(sky, (cam.height, cam.width, 3))
        building = scene.building_rgb[np.maximum(material, 0)][None, :, :] * (1.0 - 0.25 * window[..., None])
        tree = np.array(_TREE_RGB) * (1.0 + 0.25 * texture[..., None])
        skyline = np.where(is_tree[..., None], tree, building)
        skyline = np.where(
            ground[..., None], np.array(_GROUND_RGB) * (1.0 + 0.2 * texture[..., None]), skyline
        )
        skyline = (1.0 - scene.haze) * skyline + scene.haze * scene.sky_horizon
        cloud = np.broadcast_to(scene.cloud_rgb, (1, 1, 3))
        if bank:  # a darker, shadowed base brightening upwards
            shade = 0.75 + 0.25 * np.clip((v - scene.occluders[0].edge_v) * cam.f / 40.0, 0.0, 1.0)
            occluder = scene.cloud_rgb * shade[..., None]
        else:
            occluder = scene.tower_rgb * (1.0 - 0.25 * window[..., None])
    shape = (cam.height, cam.width, 1 if thermal else 3)
    return StaticLayers(
        sky=np.ascontiguousarray(np.broadcast_to(sky, shape), dtype=np.float32),
        cloud_value=np.ascontiguousarray(
            np.broadcast_to(cloud, (*shape[:2], shape[2])) if thermal else cloud, dtype=np.float32
        ),
        skyline_alpha=sky_alpha.astype(np.float32)[..., None],
        skyline=np.ascontiguousarray(np.broadcast_to(skyline, shape), dtype=np.float32),
        occluder_alpha=None if occ_alpha is None else occ_alpha[..., None],
        occluder=None
        if occ_alpha is None
        else np.ascontiguousarray(np.broadcast_to(occluder, shape), dtype=np.float32),
    )


@dataclass(frozen=True)
class CloudCanvas:
    """Cloud opacity on a canvas wider than the image by the drift over the sequence; frame ``t``
    is the window starting at canvas column ``pad - wind_px * t``."""

    alpha: np.ndarray  # float32[H, W + pad + pad_right]
    pad: float
    wind_px: float
    width: int

    def at(self, t: int) -> np.ndarray:
        """Cloud opacity of frame ``t``, float32[H, W] (bilinear sub-pixel shift)."""
        shift = self.pad - self.wind_px * t
        m = np.array([[1.0, 0.0, shift], [0.0, 1.0, 0.0]], dtype=np.float64)
        return cv2.warpAffine(
            self.alpha,
            m,
            (self.width, self.alpha.shape[0]),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )


def cloud_canvas(scene: Scene, cam: Camera, n: int, rng) -> CloudCanvas:
    """Evaluate the drifting clouds once for the whole sequence on ``cam``'s grid, with camera-local
    puffy texture (``rng``)."""
    wind_px = scene.wind * cam.f
    pad = math.ceil(max(0.0, wind_px) * n) + 2
    pad_right = math.ceil(max(0.0, -wind_px) * n) + 2
    width = cam.width + pad + pad_right
    alpha = scene.clouds.alpha(cam, width, cam.height, x_shift=pad)
    if scene.clouds.rows.size:
        texture = _smooth_noise(rng, (cam.height, width), 0.02 * cam.width)
        alpha = np.clip(alpha * (1.0 + 0.3 * texture), 0.0, 1.0)
    return CloudCanvas(alpha.astype(np.float32), float(pad), wind_px, cam.width)
