"""Per-modality frame rendering of a planned sequence: visible (RGB) and thermal (gray as 3 channels).

Each frame is composed back to front on float32 arrays the size of the image (``scene.StaticLayers``):
sky, drifting clouds, skyline, birds, the target, occluders; then the sensor model. Only the sprite
(``sprite.rasterize``) and the birds are drawn on small patches. Frames are yielded one at a time as
``H x W x 3`` uint8 **RGB** (thermal: the gray level in all three channels).

- Visible: the drone is a dark or light gray silhouette; rotor discs are translucent. Low illumination
  (LI) multiplies the image by ``li_gain`` and raises the noise std to ``li_noise_std``.
- Thermal: the target adds ``delta * heat`` to its background (body 1.0, motors 0.9, arms 0.55, rotor
  discs 0.2 of ``thermal.target_delta``); thermal crossover (TC) multiplies ``delta`` by the tier's
  ``attributes.tc_contrast`` factor. Optics blur (``thermal.blur_sigma``), then column/row fixed-pattern
  noise and temporal noise.

Random draws come from the modality's own generator, in a fixed order (appearance, static texture,
then one noise field per frame), so conditions of one modality (LI, TC) never change the other
modality's frames, and a condition changes only what it acts on.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import cv2
import numpy as np

from uavfuse.data.synth.geometry import Camera
from uavfuse.data.synth.scene import Birds, cloud_canvas, static_layers
from uavfuse.data.synth.sprite import SpritePatch, rasterize

HEAT = (1.0, 0.55, 0.9, 0.2)  # body, arms, motors, rotor discs
_RGB_PART_SHADE = (1.0, 0.9, 0.75, 1.1)
_MOTORS = 2  # index of the motors in the part order (body, arms, motors, rotors)


def _clip_patch(patch: SpritePatch, width: int, height: int):
    """Image slices and patch slices of the part of ``patch`` inside the image (None if outside)."""
    h, w = patch.coverage.shape
    xa, xb = max(patch.x0, 0), min(patch.x0 + w, width)
    ya, yb = max(patch.y0, 0), min(patch.y0 + h, height)
    if xa >= xb or ya >= yb:
        return None
    return (slice(ya, yb), slice(xa, xb)), (
        slice(ya - patch.y0, yb - patch.y0),
        slice(xa - patch.x0, xb - patch.x0),
    )


def _bird_patches(birds: Birds, cam: Camera, t: int) -> list[tuple[SpritePatch, int]]:
    """Soft elliptic blobs (wings spread and fold with the flap), one per bird in front of ``cam``."""
    out = []
    centres = cam.to_px(birds.position[t])
    for b in range(birds.size.size):
        size = birds.size[b] * cam.f
        flap = 0.55 + 0.45 * abs(math.cos(math.pi * t / birds.flap_period[b]))
        sx, sy = max(0.5 * size * flap, 0.35), max(0.22 * size, 0.3)
        cx, cy = centres[b]
        x0, y0 = math.floor(cx - 3 * sx), math.floor(cy - 3 * sy)
        xs = np.arange(x0, math.ceil(cx + 3 * sx) + 1) + 0.5
        ys = np.arange(y0, math.ceil(cy + 3 * sy) + 1) + 0.5
        blob = np.outer(np.exp(-0.5 * ((ys - cy) / sy) ** 2), np.exp(-0.5 * ((xs - cx) / sx) ** 2))
        cov = np.minimum(1.3 * blob, 1.0).astype(np.float32)
        out.append((SpritePatch(x0, y0, cov, cov[..., None]), b))
    return out


def _quantize(frame: np.ndarray) -> np.ndarray:
    """Round to nearest (ties to even) and saturate to uint8; ``frame`` is clipped in place."""
    np.clip(frame, 0.0, 255.0, out=frame)
    return cv2.convertScaleAbs(frame).reshape(frame.shape)


def _add_noise(frame: np.ndarray, std: float, rng: np.random.Generator) -> None:
    """Add N(0, std^2) per element in place, from OpenCV's generator seeded by ``rng`` (several times
    faster than NumPy's float32 normals at 1080p; deterministic for a given seed)."""
    noise = np.empty((frame.shape[0], frame.size // frame.shape[0]), dtype=np.float32)  # one channel
    cv2.setRNGSeed(int(rng.integers(1, 2**31 - 1)))
    cv2.randn(noise, 0.0, float(std))
    frame += noise.reshape(frame.shape)


def _composer(layers, gain: float):
    """Per-frame background = ``base + clouds * cloud_delta`` (clouds are behind the skyline), scaled
    by ``gain``; and the occluder (bounding rows/cols, coverage, value) or None."""
    a = layers.skyline_alpha
    base = (layers.sky * (1.0 - a) + layers.skyline * a) * np.float32(gain)
    cloud_delta = (layers.cloud_value - layers.sky) * (1.0 - a) * np.float32(gain)
    occluder = None
    if layers.occluder_alpha is not None:
        rows = np.flatnonzero(layers.occluder_alpha[..., 0].any(axis=1))
        cols = np.flatnonzero(layers.occluder_alpha[..., 0].any(axis=0))
        if rows.size:
            box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
            occluder = (box, layers.occluder_alpha[box], layers.occluder[box] * np.float32(gain))
    return base.astype(np.float32), cloud_delta.astype(np.float32), occluder


def _background(base, cloud_delta, canvas, has_clouds: bool, t: int) -> np.ndarray:
    if not has_clouds:
        return base.copy()
    return base + canvas.at(t)[..., None] * cloud_delta


def _occlude(frame: np.ndarray, occluder) -> None:
    if occluder is not None:
        box, alpha, value = occluder
        sub = frame[box]
        sub += alpha * (value - sub)


def render_visible(plan) -> Iterator[np.ndarray]:
    """Frames of the visible camera of ``plan`` (a ``sequence.SequencePlan``), H x W x 3 uint8 RGB."""
    cfg, cam, traj, scene, cond = plan.cfg, plan.cams["visible"], plan.traj, plan.scene, plan.conditions
    rng = np.random.Generator(np.random.PCG64(plan.render_seeds["visible"]))
    t_cfg = cfg.target
    light = rng.random() < t_cfg.light_share
    dark_gray, light_gray = rng.uniform(*t_cfg.dark_gray), rng.uniform(*t_cfg.light_gray)
    tint = rng.uniform(-8.0, 8.0, size=3)
    gray = light_gray if light else dark_gray
    noise_std = rng.uniform(*cfg.visible.noise_std)
    layers = static_layers(scene, cam, thermal=False, rng=rng)
    canvas = cloud_canvas(scene, cam, plan.n_frames, rng)
    gain = cond.li_gain if cond.li else 1.0
    std = cond.li_noise_std if cond.li else noise_std
    part_gray = np.full(len(_RGB_PART_SHADE), gray)
    if light:  # a white shell keeps its dark motors
        part_gray[_MOTORS] = dark_gray
    colours = np.clip(np.array(_RGB_PART_SHADE)[:, None] * part_gray[:, None] + tint, 0, 255) * gain
    bird_gray = scene.birds.gray * gain
    base, cloud_delta, occluder = _composer(layers, gain)
    has_clouds = scene.clouds.rows.size > 0
    centre, span = cam.to_px(traj.center), traj.span * cam.f
    for t in range(plan.n_frames):
        frame = _background(base, cloud_delta, canvas, has_clouds, t)
        for patch, b in _bird_patches(scene.birds, cam, t):
            where = _clip_patch(patch, cam.width, cam.height)
            if where is not None:
                img, sub = where
                frame[img] += patch.value[sub] * (np.float32(bird_gray[b]) - frame[img])
        patch = rasterize(
            tuple(centre[t]), float(span[t]), float(traj.yaw[t]), traj.shape, colours, t_cfg.rotor_alpha
        )
        where = _clip_patch(patch, cam.width, cam.height)
        if where is not None:
            img, sub = where
            frame[img] = frame[img] * (1.0 - patch.coverage[sub][..., None]) + patch.value[sub]
        _occlude(frame, occluder)
        _add_noise(frame, std, rng)
        yield _quantize(frame)


def render_infrared(plan) -> Iterator[np.ndarray]:
    """Frames of the thermal camera of ``plan``, H x W x 3 uint8 (gray replicated to 3 channels)."""
    cfg, cam, traj, scene, cond = plan.cfg, plan.cams["infrared"], plan.traj, plan.scene, plan.conditions
    rng = np.random.Generator(np.random.PCG64(plan.render_seeds["infrared"]))
    th = cfg.thermal
    delta = rng.uniform(*th.target_delta)
    if cond.tc_tier is not None:
        delta *= cfg.attributes.tc_contrast[cond.tc_tier]
    heat = np.array(HEAT)[:, None] * delta
    noise_std = rng.uniform(*cfg.infrared.noise_std)
    fixed = (
        th.fixed_pattern_std * rng.standard_normal(cam.width)[None, :]
        + 0.5 * th.fixed_pattern_std * rng.standard_normal(cam.height)[:, None]
    ).astype(np.float32)[..., None]
    layers = static_layers(scene, cam, thermal=True, rng=rng)
    canvas = cloud_canvas(scene, cam, plan.n_frames, rng)
    base, cloud_delta, occluder = _composer(layers, 1.0)
    has_clouds = scene.clouds.rows.size > 0
    centre, span = cam.to_px(traj.center), traj.span * cam.f
    for t in range(plan.n_frames):
        frame = _background(base, cloud_delta, canvas, has_clouds, t)
        for patch, b in _bird_patches(scene.birds, cam, t):
            where = _clip_patch(patch, cam.width, cam.height)
            if where is not None:
                img, sub = where
                frame[img] += np.float32(scene.birds.heat[b]) * patch.value[sub]
        patch = rasterize(
            tuple(centre[t]), float(span[t]), float(traj.yaw[t]), traj.shape, heat, cfg.target.rotor_alpha
        )
        where = _clip_patch(patch, cam.width, cam.height)
        if where is not None:
            img, sub = where
            frame[img] += patch.value[sub]
        _occlude(frame, occluder)
        if th.blur_sigma > 0:
            frame = cv2.GaussianBlur(frame, (0, 0), sigmaX=th.blur_sigma)[..., None]
        frame += fixed
        _add_noise(frame, noise_std, rng)
        gray = _quantize(frame)
        yield np.repeat(gray, 3, axis=2)


RENDERERS = {"visible": render_visible, "infrared": render_infrared}
