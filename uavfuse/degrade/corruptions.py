"""Per-frame corruptions of one modality's frames, each a simple physical model at severities 0–4.

Images are H×W×3 uint8 RGB (the thermal stream's three channels are equal); the target box, where a
corruption needs it, is ``[x, y, w, h]`` top-left in that frame's pixels, or None when the target is
absent. Severity 0 returns the input array itself (bit for bit the clean frame); each step up strengthens
the one parameter of the model listed in :data:`CORRUPTIONS` (``levels[s]``). Randomness comes from
``numpy.random.default_rng([seed, crc32(sequence), frame, crc32(modality/name)])``, so a corruption is
deterministic per (seed, sequence, frame) and independent of the order frames are processed in; a fixed
pattern (the thermal non-uniformity stripes) is drawn from ``[seed, crc32(sequence), crc32(...)]`` alone,
the same on every frame of a sequence, as a real sensor's is.

Visible (RGB camera):

- ``low_light``: less light reaching the sensor — the frame's linear radiance (sRGB decoded with γ = 2.2)
  scaled by ``gain``, photon shot noise drawn as Poisson counts of photo-electrons (400 for full white
  at gain 1, so 40 at gain 0.1), then re-encoded (no auto-exposure: the frame gets darker and grainier).
- ``haze``: Koschmieder's law, I = J·t + A·(1 − t), with transmission ``t`` uniform over the frame (far
  targets, one depth) and a bright grey airlight A = 0.85 · 255: contrast pulled toward the airlight.
- ``motion_blur``: camera shake during the exposure — a line kernel of ``length`` (fraction of the
  frame's width) at a random angle.
- ``noise``: sensor read noise, i.i.d. Gaussian of ``sigma`` grey levels per pixel and channel.
- ``occlusion``: branches, wires, structure in front of the lens — dark rectangles of random size
  (4–16 % of the shorter side each) placed uniformly until they cover ``area`` of the frame.

Infrared (thermal camera):

- ``crossover``: thermal crossover, the drone near the temperature of what is behind it — inside the
  target box each pixel v becomes b + (v − b)·(1 − ``pull``), b the mean of a ring around the box (the
  local background); identity when the target is absent.
- ``noise``: temporal noise (Gaussian ``sigma`` grey levels) plus fixed-pattern column stripes of
  standard deviation 0.6 · ``sigma`` (a microbolometer's non-uniformity, the same on every frame).
- ``blur``: defocus or atmospheric blur, a Gaussian of ``sigma`` pixels.
- ``decoys``: ``count`` drone-like warm blobs (Gaussian, the target's size, as warm as its hottest
  pixel, cut at one target size from their centre) whose centres lie at least two target sizes from
  the target box, so the target itself is untouched: birds, vents, other aircraft.

Written here because no maintained library offers these models with severities tied to a seed,
sequence and frame and aware of the target box (imgaug / albumentations draw from global state and know
nothing of the target).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from uavfuse.errors import ConfigError
from uavfuse.names import MODALITIES

__all__ = ["CORRUPTIONS", "SEVERITIES", "Corruption", "corrupt"]

SEVERITIES = (0, 1, 2, 3, 4)
AIRLIGHT = 0.85 * 255.0
GAMMA = 2.2
FULL_WELL = 400.0  # photo-electrons for full white at gain 1

Box = Sequence[float] | None
Model = Callable[[np.ndarray, float, np.random.Generator, Box, np.random.Generator], np.ndarray]


@dataclass(frozen=True)
class Corruption:
    """One corruption of one modality: its ``parameter`` at each severity (``levels[0]`` is the identity's)
    and the ``model`` applying it: (float32 image H×W×3 in [0, 255], level, frame rng, box, sequence rng)
    → float32 image."""

    modality: str
    name: str
    parameter: str
    levels: tuple[float, ...]
    model: Model


def _low_light(img, gain, rng, box, _seq_rng):
    electrons = rng.poisson(FULL_WELL * gain * (img / 255.0) ** GAMMA)  # fewer photons: more shot noise
    return 255.0 * np.clip(electrons / FULL_WELL, 0.0, 1.0) ** (1.0 / GAMMA)


def _haze(img, transmission, rng, box, _seq_rng):
    return img * transmission + AIRLIGHT * (1.0 - transmission)


def _motion_blur(img, length, rng, box, _seq_rng):
    pixels = length * img.shape[1]  # the streak, anti-aliased at its ends so any length is exact
    size = 2 * int(np.ceil(pixels / 2)) + 1
    offsets = np.abs(np.arange(size) - size // 2)
    kernel = np.zeros((size, size), np.float32)
    kernel[size // 2, :] = np.clip(pixels / 2 + 0.5 - offsets, 0.0, 1.0)
    angle = float(rng.uniform(0.0, 180.0))
    rotation = cv2.getRotationMatrix2D((size / 2 - 0.5, size / 2 - 0.5), angle, 1.0)
    kernel = cv2.warpAffine(kernel, rotation, (size, size))
    return cv2.filter2D(img, -1, kernel / kernel.sum(), borderType=cv2.BORDER_REFLECT)


def _gaussian_noise(img, sigma, rng, box, _seq_rng):
    return img + rng.normal(0.0, sigma, img.shape)


def _occlusion(img, area, rng, box, _seq_rng):
    height, width = img.shape[:2]
    mask = np.zeros((height, width), bool)
    side = min(height, width)
    while mask.mean() < area:
        h, w = (int(v) for v in rng.uniform(0.04, 0.16, 2) * side + 1)
        y, x = int(rng.integers(0, height - h + 1)), int(rng.integers(0, width - w + 1))
        mask[y : y + h, x : x + w] = True
    out = img.copy()
    out[mask] = rng.uniform(10.0, 40.0)
    return out


def _box_slices(box: Sequence[float], shape: tuple[int, ...], margin: float = 0.0) -> tuple[slice, slice]:
    x, y, w, h = (float(v) for v in box)
    x0, y0 = int(np.floor(x - margin * w)), int(np.floor(y - margin * h))
    x1, y1 = int(np.ceil(x + w + margin * w)), int(np.ceil(y + h + margin * h))
    return slice(max(y0, 0), min(y1, shape[0])), slice(max(x0, 0), min(x1, shape[1]))


def _crossover(img, pull, rng, box, _seq_rng):
    if box is None:
        return img
    inner = _box_slices(box, img.shape)
    outer = _box_slices(box, img.shape, margin=1.0)
    ring = np.zeros(img.shape[:2], bool)
    ring[outer] = True
    ring[inner] = False
    if not ring.any() or img[inner].size == 0:
        return img
    background = img[ring].mean(axis=0)
    out = img.copy()
    out[inner] = background + (img[inner] - background) * (1.0 - pull)
    return out


def _thermal_noise(img, sigma, rng, box, seq_rng):
    stripes = seq_rng.normal(0.0, 1.0, img.shape[1])[None, :, None] * (sigma * 0.6)
    temporal = rng.normal(0.0, sigma, img.shape[:2])[..., None]
    return img + temporal + stripes


def _gaussian_blur(img, sigma, rng, box, _seq_rng):
    return cv2.GaussianBlur(img, (0, 0), sigmaX=sigma, borderType=cv2.BORDER_REFLECT)


def _decoys(img, count, rng, box, _seq_rng):
    height, width = img.shape[:2]
    if box is None:
        size, peak = 8.0, float(img.max())
    else:
        size = max(4.0, float(np.mean(box[2:])))
        inner = _box_slices(box, img.shape)
        peak = float(img[inner].max()) if img[inner].size else float(img.max())
    out, placed, tries = img.copy(), 0, 0
    while placed < int(count) and tries < 100:
        tries += 1
        cx, cy = rng.uniform(size, width - size), rng.uniform(size, height - size)
        if box is not None:
            x, y, w, h = (float(v) for v in box)
            if x - 2 * size <= cx <= x + w + 2 * size and y - 2 * size <= cy <= y + h + 2 * size:
                continue  # would come within a target size of the target
        # the blob is 0 beyond one size from its centre: only the pixels of its square (plus one) change
        rows = slice(max(int(np.floor(cy - size)) - 1, 0), min(int(np.ceil(cy + size)) + 2, height))
        cols = slice(max(int(np.floor(cx - size)) - 1, 0), min(int(np.ceil(cx + size)) + 2, width))
        yy = np.arange(rows.start, rows.stop, dtype=np.float32)[:, None]
        xx = np.arange(cols.start, cols.stop, dtype=np.float32)[None, :]
        d2 = (xx - cx) ** 2 + (yy - cy) ** 2
        blob = np.where(d2 <= size**2, np.exp(-d2 / (2 * (size / 3) ** 2)), 0.0)[..., None]
        window = out[rows, cols]
        out[rows, cols] = np.maximum(window, window + (peak - window) * blob)
        placed += 1
    return out


_TABLE = (
    ("visible", "low_light", "gain", (1.0, 0.5, 0.3, 0.18, 0.1), _low_light),
    ("visible", "haze", "transmission", (1.0, 0.75, 0.55, 0.35, 0.2), _haze),
    ("visible", "motion_blur", "length", (0.0, 0.01, 0.02, 0.035, 0.05), _motion_blur),
    ("visible", "noise", "sigma", (0.0, 5.0, 10.0, 20.0, 35.0), _gaussian_noise),
    ("visible", "occlusion", "area", (0.0, 0.05, 0.1, 0.2, 0.35), _occlusion),
    ("infrared", "crossover", "pull", (0.0, 0.3, 0.55, 0.75, 0.9), _crossover),
    ("infrared", "noise", "sigma", (0.0, 3.0, 6.0, 12.0, 20.0), _thermal_noise),
    ("infrared", "blur", "sigma", (0.0, 0.8, 1.5, 2.5, 4.0), _gaussian_blur),
    ("infrared", "decoys", "count", (0, 1, 2, 4, 6), _decoys),
)
CORRUPTIONS: dict[tuple[str, str], Corruption] = {
    (modality, name): Corruption(modality, name, parameter, tuple(levels), model)
    for modality, name, parameter, levels, model in _TABLE
}
"""(modality, name) → :class:`Corruption`; the per-frame ones (module docs)."""


def _key(text: str) -> int:
    return zlib.crc32(text.encode("utf-8"))


def corrupt(
    img: np.ndarray,
    modality: str,
    name: str,
    severity: int,
    *,
    seed: int,
    sequence: str,
    frame: int,
    box: Box = None,
) -> np.ndarray:
    """``img`` (H×W×3 uint8 RGB of ``modality``) under corruption ``name`` at ``severity`` (0–4) for frame
    ``frame`` of ``sequence`` under ``seed``; ``box`` the target ``[x, y, w, h]`` in the frame's pixels or
    None. Severity 0 returns ``img`` itself; otherwise a new uint8 array of the same shape."""
    if modality not in MODALITIES:
        raise ConfigError(f"corruption modality must be one of {MODALITIES}, got {modality!r}")
    corruption = CORRUPTIONS.get((modality, name))
    if corruption is None:
        known = sorted(n for m, n in CORRUPTIONS if m == modality)
        raise ConfigError(f"unknown {modality} corruption {name!r}; known: {known}")
    if isinstance(severity, bool) or severity not in SEVERITIES:
        raise ConfigError(f"corruption severity must be one of {SEVERITIES}, got {severity!r}")
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"expected an H×W×3 uint8 image, got {img.dtype} {img.shape}")
    if severity == 0:
        return img
    which = _key(f"{modality}/{name}")
    rng = np.random.default_rng([seed, _key(sequence), frame, which])
    seq_rng = np.random.default_rng([seed, _key(sequence), which])
    level = corruption.levels[severity]
    out = corruption.model(img.astype(np.float32), level, rng, box, seq_rng)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
