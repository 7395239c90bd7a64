"""Structured configuration of the synthetic Anti-UAV generator (``SynthConfig``) and its validation.

Every knob of the generator lives here; the Hydra presets ``conf/synth/{tiny,default,paper}.yaml``
state deltas against these defaults, which are the CPU demo (``default``). Units used throughout:

- *px*: pixels of the named camera; *visible px* means pixels of the visible camera of that sequence.
- *gray levels*: 8-bit intensity, 0..255.
- *shares*: probabilities per sequence (e.g. ``attributes.tc = 0.2`` gives about 20 % TC sequences).
- ranges are ``[lo, hi]`` lists, drawn uniformly per sequence unless stated otherwise (integer ranges
  include both ends).

``validate_config`` raises ``ConfigError`` naming the knob; ``config_hash`` is the content hash written
to ``<root>/synth.json``; ``register_configs`` puts the schemas into Hydra's ConfigStore.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any

from uavfuse.errors import ConfigError
from uavfuse.names import SPLITS

GENERATOR_VERSION = 3
"""Bumped whenever the generator's output for a given config changes; part of ``config_hash``."""

TIER_NAMES = ("easy", "mid", "hard")


def _pair(lo: float, hi: float):
    return field(default_factory=lambda: [lo, hi])


@dataclass
class SplitSizes:
    """Number of sequences per split (test: 60, enough sequences for the demo's headline to be decided by
    a paired interval; test costs inference only)."""

    train: int = 40
    val: int = 12
    test: int = 60


@dataclass
class CameraConfig:
    """One camera of the (unregistered) rig. Pinhole, square pixels, axes parallel to the rig axis.

    ``offset_deg`` = (right, up) angle of this camera's optical axis from the rig axis; each
    component is jittered per sequence by ``U(-offset_jitter_deg, +offset_jitter_deg)``, and the
    horizontal field of view by a relative ``U(-hfov_jitter, +hfov_jitter)``.
    """

    width: int = 384
    height: int = 216
    hfov_deg: float = 40.0
    hfov_jitter: float = 0.03
    offset_deg: list[float] = _pair(0.0, 0.0)
    offset_jitter_deg: float = 0.0
    noise_std: list[float] = _pair(1.5, 3.0)  # temporal sensor noise, gray levels


def _visible_camera() -> CameraConfig:
    # 27° across 384 px: 1.5x the thermal camera's angular resolution (the paper preset's rig has
    # 2.4x), so the drone covers about as many pixels in both streams at native size
    return CameraConfig(hfov_deg=27.0)


def _infrared_camera() -> CameraConfig:
    return CameraConfig(
        width=320,
        height=256,
        hfov_deg=34.0,
        hfov_jitter=0.03,
        offset_deg=[0.5, 1.5],
        offset_jitter_deg=0.3,
        noise_std=[1.5, 3.0],
    )


@dataclass
class TargetConfig:
    """The drone sprite: body, 4 or 6 arms with motors, and translucent rotor discs."""

    size_px: list[float] = _pair(15.0, 48.0)  # rotor-tip-to-tip span in visible px, log-uniform
    min_size_px: float = 6.0  # the whole size track is scaled up so no camera renders it smaller
    squash: list[float] = _pair(0.4, 0.7)  # vertical foreshortening of the rotor plane
    hexa_share: float = 0.2  # share of six-armed drones
    light_share: float = 0.2  # share of light (white) drones in RGB; the rest are dark
    dark_gray: list[float] = _pair(15.0, 70.0)  # RGB gray level of a dark drone
    light_gray: list[float] = _pair(175.0, 235.0)  # RGB gray level of a light drone
    rotor_alpha: float = 0.45  # coverage of a spinning rotor disc
    yaw_step_deg: float = 40.0  # yaw random walk: max change between yaw waypoints (every 20 frames)


@dataclass
class MotionConfig:
    """World trajectory: waypoints joined by a monotone cubic (PCHIP), sampled at integer frames.

    Speeds are in units of the FM threshold ``attributes.fm_speed``. Outside fast-motion bursts every
    segment between waypoints is slower than ``cap = 0.95 * fm_speed / 3`` in every camera (PCHIP's
    derivative is at most three times the segment's mean slope), so a non-FM sequence never reaches
    the FM threshold.
    """

    waypoint_gap: list[int] = _pair(6, 16)  # frames between free waypoints
    cruise: list[float] = _pair(0.4, 1.0)  # cruise speed as a fraction of cap, per sequence
    fm_bursts: list[int] = _pair(1, 2)  # bursts per FM sequence
    fm_burst_frames: list[int] = _pair(3, 6)  # frames per burst
    fm_burst_speed: list[float] = _pair(1.5, 2.5)  # burst speed in units of fm_speed
    sv_span: list[float] = _pair(1.2, 1.6)  # SV sequences: size ratio = sv_ratio ** U(sv_span)
    scale_wobble: float = 0.5  # non-SV: size ratio stays below sv_ratio ** scale_wobble
    band_frac: float = 0.3  # share of the free region reserved for an occluder (tower or cloud bank)


@dataclass
class PresenceConfig:
    """Target presence per modality and the absence events that realise it.

    Absent-frame budgets: ``shared * min(1 - visible, 1 - infrared)`` of all frames are absent in both
    (occlusion events), the rest of each modality's absence is out of that camera's view while the
    other camera still sees the target. ``ov_share`` / ``oc_share`` of the sequences carry one event
    of that kind (exclusive: at most one absence event per sequence, so ``ov_share + oc_share <= 1``);
    event lengths follow from the budgets (``budget * T / share``, jittered by
    ``U(1 - length_jitter, 1 + length_jitter)``).
    """

    visible: float = 0.94
    infrared: float = 0.99
    shared: float = 1.0  # the CPU demo's visible view lies inside the thermal one: no thermal-only absence
    ov_share: float = 0.3
    oc_share: float = 0.2
    length_jitter: float = 0.5
    oc_cloud_share: float = 0.4  # occluder is a cloud bank (else a tower)
    min_visible_frac: float = 0.5  # exist = 1 iff this share of the sprite's coverage is visible
    box_alpha: float = 0.25  # the box spans the pixels whose visible coverage reaches this
    zero_rect_share: float = 0.1  # absent frames written as [0, 0, 0, 0] instead of []


@dataclass
class AttributeConfig:
    """Per-sequence challenge attributes: shares, strengths and the thresholds that define them.

    TC, LI and LR are imaging conditions drawn per sequence (flag = condition applied); FM, SV, OV
    and OC are measured on what was rendered (``labels.measure_attributes``).
    """

    tc: float = 0.2
    fm: float = 0.3
    sv: float = 0.3
    li: float = 0.2
    lr: float = 0.2
    tc_tier_weights: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])  # easy, mid, hard
    # target contrast factor per TC tier; the CPU demo keeps a learnable floor (the paper preset uses
    # 0.5 / 0.25 / 0.1)
    tc_contrast: dict[str, float] = field(default_factory=lambda: {"easy": 0.5, "mid": 0.3, "hard": 0.2})
    li_gain: list[float] = _pair(0.12, 0.3)  # RGB brightness factor under low illumination (dusk)
    li_noise_std: list[float] = _pair(7.0, 12.0)  # RGB noise std under low illumination
    lr_factor: float = 0.5  # LR: the target span is multiplied by this
    fm_speed: float = 0.03  # FM: centre displacement per frame / image diagonal, in some modality
    sv_ratio: float = 2.0  # SV: max / min target span over present frames, in some modality


@dataclass
class SceneConfig:
    """Backdrop: sky, clouds, skyline, birds. Sizes are fractions of the visible image."""

    horizon: list[float] = _pair(0.8, 1.02)  # horizon row / visible image height
    overcast_share: float = 0.25
    clouds: list[int] = _pair(0, 5)
    cloud_width: list[float] = _pair(0.08, 0.4)  # / visible width
    cloud_opacity: list[float] = _pair(0.3, 0.85)
    wind_px: float = 0.3  # max |cloud drift| in visible px per frame
    skyline_height: list[float] = _pair(0.03, 0.18)  # building heights / visible height
    building_width: list[float] = _pair(0.03, 0.14)  # / visible width
    tree_share: float = 0.35  # share of skyline stretches that are treelines
    birds: list[int] = _pair(0, 3)
    bird_size_px: list[float] = _pair(1.5, 4.0)  # visible px
    bird_speed: list[float] = _pair(0.5, 2.0)  # in units of the target's cap speed


@dataclass
class ThermalConfig:
    """Infrared appearance in gray levels: a cool sky, warm buildings, a hot target."""

    sky: list[float] = _pair(25.0, 60.0)  # zenith level
    horizon_warming: list[float] = _pair(15.0, 40.0)  # added towards the horizon
    cloud_warming: list[float] = _pair(10.0, 35.0)  # added by an opaque cloud
    building: list[float] = _pair(80.0, 130.0)
    tree: list[float] = _pair(65.0, 100.0)
    target_delta: list[float] = _pair(90.0, 150.0)  # normal target contrast over its background
    bird_delta: list[float] = _pair(20.0, 50.0)
    fixed_pattern_std: float = 1.0  # column/row fixed-pattern noise
    blur_sigma: float = 0.6  # optics, px


@dataclass
class SynthConfig:
    """Everything that determines a synthetic dataset; same config (incl. seed) = identical output."""

    name: str = "default"
    seed: int = 0
    splits: SplitSizes = field(default_factory=SplitSizes)
    n_frames: list[int] = _pair(30, 50)
    fps: float = 25.0
    visible: CameraConfig = field(default_factory=_visible_camera)
    infrared: CameraConfig = field(default_factory=_infrared_camera)
    target: TargetConfig = field(default_factory=TargetConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    presence: PresenceConfig = field(default_factory=PresenceConfig)
    attributes: AttributeConfig = field(default_factory=AttributeConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    thermal: ThermalConfig = field(default_factory=ThermalConfig)


@dataclass
class SynthAppConfig:
    """Schema of the ``uavfuse data synth`` Hydra app (``conf/data_synth.yaml``)."""

    synth: SynthConfig = field(default_factory=SynthConfig)
    out: str = "data/synth/default"
    seed: int = 0
    overwrite: bool = False
    num_workers: int = 2


@functools.cache
def register_configs() -> None:
    """Register the app schema (``data_synth_schema``) and the group schema (``synth/schema``), once per
    process."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="data_synth_schema", node=SynthAppConfig)
    cs.store(group="synth", name="schema", node=SynthConfig)


def as_synth_config(cfg: Any) -> SynthConfig:
    """``cfg`` as a ``SynthConfig``: a ``SynthConfig`` as is, a DictConfig/dict merged onto the schema."""
    if isinstance(cfg, SynthConfig):
        return cfg
    from omegaconf import DictConfig, OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        if isinstance(cfg, DictConfig) and OmegaConf.get_type(cfg) is SynthConfig:
            return OmegaConf.to_object(cfg)  # a composed node, typed by the schema already (≈30× faster)
        if isinstance(cfg, DictConfig):  # resolve interpolations against its own root first
            cfg = OmegaConf.to_container(cfg, resolve=True)
        node = OmegaConf.merge(OmegaConf.structured(SynthConfig), cfg)
        return OmegaConf.to_object(node)
    except OmegaConfBaseException as exc:
        raise ConfigError(f"synth config does not match SynthConfig: {exc}") from exc


def config_dict(cfg: SynthConfig) -> dict:
    """Plain nested dict of ``cfg`` (JSON-able), as stored in the manifest."""
    return dataclasses.asdict(cfg)


def config_hash(cfg: SynthConfig) -> str:
    """SHA-256 of the canonical JSON of ``cfg`` plus ``GENERATOR_VERSION`` (hex)."""
    payload = json.dumps(
        {"generator": GENERATOR_VERSION, "config": config_dict(cfg)}, sort_keys=True, separators=(",", ":")
    )
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def _fail(knob: str, value: object, why: str) -> None:
    raise ConfigError(f"synth.{knob} = {value!r}: {why}")


def _check_range(knob: str, value: list, lo: float | None = None, hi: float | None = None) -> None:
    if len(value) != 2:
        _fail(knob, value, "must be a [lo, hi] pair")
    if not all(math.isfinite(v) for v in value) or value[0] > value[1]:
        _fail(knob, value, "needs finite lo <= hi")
    if lo is not None and value[0] < lo:
        _fail(knob, value, f"lo must be >= {lo}")
    if hi is not None and value[1] > hi:
        _fail(knob, value, f"hi must be <= {hi}")


def _check_share(knob: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        _fail(knob, value, "must be a share in [0, 1]")


def _check_camera(name: str, cam: CameraConfig) -> None:
    for dim in ("width", "height"):
        value = getattr(cam, dim)
        if value < 16 or value % 2:
            _fail(f"{name}.{dim}", value, "must be an even number >= 16 (mp4v encodes 4:2:0)")
    if not 1.0 <= cam.hfov_deg <= 120.0:
        _fail(f"{name}.hfov_deg", cam.hfov_deg, "must be in [1, 120] degrees")
    if not 0.0 <= cam.hfov_jitter < 0.5:
        _fail(f"{name}.hfov_jitter", cam.hfov_jitter, "must be in [0, 0.5)")
    if len(cam.offset_deg) != 2:
        _fail(f"{name}.offset_deg", cam.offset_deg, "must be [right, up] in degrees")
    if cam.offset_jitter_deg < 0:
        _fail(f"{name}.offset_jitter_deg", cam.offset_jitter_deg, "must be >= 0")
    _check_range(f"{name}.noise_std", cam.noise_std, lo=0.0)


def validate_config(cfg: SynthConfig) -> None:
    """Raise ``ConfigError`` naming the first knob that cannot be generated as given.

    Geometry that depends on the per-sequence draw (e.g. whether a camera edge leaves room for an
    out-of-view excursion) is checked per sequence by the planner, which then skips that event.
    """
    if cfg.fps <= 0:
        _fail("fps", cfg.fps, "must be > 0")
    for split in SPLITS:
        if getattr(cfg.splits, split) < 0:
            _fail(f"splits.{split}", getattr(cfg.splits, split), "must be >= 0")
    _check_range("n_frames", cfg.n_frames, lo=2)
    _check_camera("visible", cfg.visible)
    _check_camera("infrared", cfg.infrared)

    t = cfg.target
    _check_range("target.size_px", t.size_px, lo=1e-3)
    if t.min_size_px <= 0:
        _fail("target.min_size_px", t.min_size_px, "must be > 0")
    _check_range("target.squash", t.squash, lo=0.05, hi=1.0)
    for knob in ("hexa_share", "light_share", "rotor_alpha"):
        _check_share(f"target.{knob}", getattr(t, knob))
    _check_range("target.dark_gray", t.dark_gray, lo=0, hi=255)
    _check_range("target.light_gray", t.light_gray, lo=0, hi=255)

    m = cfg.motion
    _check_range("motion.waypoint_gap", m.waypoint_gap, lo=1)
    _check_range("motion.cruise", m.cruise, lo=1e-3, hi=1.0)
    _check_range("motion.fm_bursts", m.fm_bursts, lo=0)
    _check_range("motion.fm_burst_frames", m.fm_burst_frames, lo=1)
    _check_range("motion.fm_burst_speed", m.fm_burst_speed, lo=1.0)
    _check_range("motion.sv_span", m.sv_span, lo=1.0)
    if not 0.0 <= m.scale_wobble < 1.0:
        _fail("motion.scale_wobble", m.scale_wobble, "must be in [0, 1) so non-SV sequences stay below SV")
    if not 0.0 < m.band_frac < 0.8:
        _fail("motion.band_frac", m.band_frac, "must be in (0, 0.8)")

    p = cfg.presence
    for knob in ("visible", "infrared"):
        value = getattr(p, knob)
        if not 0.0 < value <= 1.0:
            _fail(f"presence.{knob}", value, "must be a fraction of frames in (0, 1]")
    for knob in ("shared", "ov_share", "oc_share", "oc_cloud_share", "zero_rect_share"):
        _check_share(f"presence.{knob}", getattr(p, knob))
    if not 0.0 <= p.length_jitter < 1.0:
        _fail("presence.length_jitter", p.length_jitter, "must be in [0, 1)")
    if not 0.0 < p.min_visible_frac < 1.0:
        _fail("presence.min_visible_frac", p.min_visible_frac, "must be in (0, 1)")
    if not 0.0 < p.box_alpha <= 1.0:
        _fail("presence.box_alpha", p.box_alpha, "must be in (0, 1]")
    if p.ov_share + p.oc_share > 1.0:
        _fail("presence.oc_share", p.oc_share, "ov_share + oc_share must be <= 1 (events are exclusive)")
    absent_vis, absent_ir = 1.0 - p.visible, 1.0 - p.infrared
    both = p.shared * min(absent_vis, absent_ir)
    if both > 0 and p.oc_share == 0:
        _fail("presence.oc_share", p.oc_share, "must be > 0: shared absences are realised by occlusions")
    if absent_vis + absent_ir - 2 * both > 0 and p.ov_share == 0:
        _fail("presence.ov_share", p.ov_share, "must be > 0: one-modality absences are out-of-view events")

    a = cfg.attributes
    for knob in ("tc", "fm", "sv", "li", "lr"):
        _check_share(f"attributes.{knob}", getattr(a, knob))
    if len(a.tc_tier_weights) != 3 or min(a.tc_tier_weights) < 0 or sum(a.tc_tier_weights) <= 0:
        _fail(
            "attributes.tc_tier_weights", a.tc_tier_weights, "needs 3 weights >= 0 (easy, mid, hard), sum > 0"
        )
    if sorted(a.tc_contrast) != sorted(TIER_NAMES):
        _fail("attributes.tc_contrast", dict(a.tc_contrast), f"needs exactly the keys {TIER_NAMES}")
    factors = [a.tc_contrast[tier] for tier in TIER_NAMES]
    if not all(0.0 < f <= 1.0 for f in factors) or not factors[0] >= factors[1] >= factors[2]:
        _fail("attributes.tc_contrast", dict(a.tc_contrast), "factors must be in (0, 1], easy >= mid >= hard")
    _check_range("attributes.li_gain", a.li_gain, lo=1e-3, hi=1.0)
    _check_range("attributes.li_noise_std", a.li_noise_std, lo=0.0)
    if not 0.0 < a.lr_factor <= 1.0:
        _fail("attributes.lr_factor", a.lr_factor, "must be in (0, 1]")
    if not 0.0 < a.fm_speed < 1.0:
        _fail("attributes.fm_speed", a.fm_speed, "must be in (0, 1) (fraction of the image diagonal)")
    if a.sv_ratio <= 1.0:
        _fail("attributes.sv_ratio", a.sv_ratio, "must be > 1")
    for name in ("visible", "infrared"):
        cam = getattr(cfg, name)
        cap_px = a.fm_speed * math.hypot(cam.width, cam.height) / 3.0
        if cap_px <= 2.0:
            _fail(
                "attributes.fm_speed",
                a.fm_speed,
                f"too small for the {name} camera ({cam.width}x{cam.height}): the non-FM speed cap "
                f"fm_speed * diagonal / 3 = {cap_px:.2f} px/frame must exceed 2 px/frame (edge crossings)",
            )

    s = cfg.scene
    _check_range("scene.horizon", s.horizon, lo=0.0, hi=2.0)
    _check_share("scene.overcast_share", s.overcast_share)
    _check_range("scene.clouds", s.clouds, lo=0)
    _check_range("scene.cloud_width", s.cloud_width, lo=1e-3)
    _check_range("scene.cloud_opacity", s.cloud_opacity, lo=0.0, hi=1.0)
    if s.wind_px < 0:
        _fail("scene.wind_px", s.wind_px, "must be >= 0")
    _check_range("scene.skyline_height", s.skyline_height, lo=0.0, hi=1.0)
    _check_range("scene.building_width", s.building_width, lo=1e-3)
    _check_share("scene.tree_share", s.tree_share)
    _check_range("scene.birds", s.birds, lo=0)
    _check_range("scene.bird_size_px", s.bird_size_px, lo=0.1)
    _check_range("scene.bird_speed", s.bird_speed, lo=0.0)

    th = cfg.thermal
    for knob in ("sky", "horizon_warming", "cloud_warming", "building", "tree", "target_delta", "bird_delta"):
        _check_range(f"thermal.{knob}", getattr(th, knob), lo=0.0, hi=255.0)
    if th.fixed_pattern_std < 0:
        _fail("thermal.fixed_pattern_std", th.fixed_pattern_std, "must be >= 0")
    if th.blur_sigma < 0:
        _fail("thermal.blur_sigma", th.blur_sigma, "must be >= 0")
