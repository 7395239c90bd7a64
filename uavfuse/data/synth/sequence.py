"""One synthetic sequence: seed -> plan (conditions, cameras, trajectory, scene) -> labels -> frames.

Randomness: ``np.random.SeedSequence([seed, split code, index])`` spawns four independent streams:
the plan, the label writing (``[]`` vs ``[0, 0, 0, 0]``), the visible renderer and the thermal
renderer. The plan draws every per-sequence decision first, in a fixed order and whether or not it is
used, so switching one condition (say LI) in the config leaves everything else about the sequence
identical, and labels are identical whether or not frames are rendered.

Stratified conditions: the uniforms that decide TC, LI, LR, FM, SV and the absence event are
stratified over each split (:func:`stratified_uniform`), so a split of ``N`` sequences carries
``floor(share * N)`` or ``ceil(share * N)`` of each, not a binomial count: a 30-sequence test split
with a 20 % share has 6 such sequences, never 2. Each uniform stays U(0, 1) per sequence.

Event budgets (``config.PresenceConfig``): with ``a_m = 1 - presence.<m>``, ``both = shared *
min(a_vis, a_ir)`` goes to occlusions and ``a_m - both`` to out-of-view events of camera ``m``.
A sequence has an OV event with probability ``ov_share``, else an OC event with probability
``oc_share / (1 - ov_share)`` (the two are exclusive), of length ``budget * T / share``, jittered
and rounded stochastically so that the expected absent frames per modality match the budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uavfuse.data.synth.config import TIER_NAMES, SynthConfig
from uavfuse.data.synth.geometry import Camera, sample_rig
from uavfuse.data.synth.labels import ModalityLabels, measure_attributes, modality_labels
from uavfuse.data.synth.render import RENDERERS
from uavfuse.data.synth.scene import Scene, occluder_alpha, sample_scene
from uavfuse.data.synth.trajectory import EventRequest, Trajectory, plan_trajectory, speed_limits
from uavfuse.names import MODALITIES

SPLIT_CODES = {"train": 0, "val": 1, "test": 2}


def sequence_name(split: str, index: int) -> str:
    """Folder name of sequence ``index`` of ``split``; unique across splits (the sidecar key)."""
    return f"synth_{split}_{index:04d}"


@dataclass(frozen=True)
class Conditions:
    """Imaging conditions and requested motion attributes of one sequence."""

    tc_tier: str | None
    li: bool
    li_gain: float
    li_noise_std: float
    lr: bool
    fm: bool
    sv: bool


@dataclass(frozen=True)
class SequencePlan:
    """Everything needed to label and render one sequence (no pixels)."""

    cfg: SynthConfig
    split: str
    index: int
    n_frames: int
    cams: dict[str, Camera]
    conditions: Conditions
    request: EventRequest
    traj: Trajectory
    scene: Scene
    label_seed: np.random.SeedSequence
    render_seeds: dict[str, np.random.SeedSequence]

    @property
    def name(self) -> str:
        return sequence_name(self.split, self.index)


@dataclass(frozen=True)
class SynthSequence:
    """A generated sequence: its plan, per-modality labels, sidecar row and (optionally) frames
    ``uint8[T, H, W, 3]`` RGB per modality."""

    plan: SequencePlan
    labels: dict[str, ModalityLabels]
    attributes: dict
    frames: dict[str, np.ndarray] | None

    @property
    def name(self) -> str:
        return self.plan.name


def _stochastic_round(x: float, u: float) -> int:
    return int(math.floor(x + u))


STRATIFIED = ("tc", "li", "lr", "fm", "sv", "absence")
"""The per-sequence decisions whose uniforms are stratified over a split (module docs)."""


def stratified_uniform(cfg: SynthConfig, split: str, index: int, decision: str, u: float) -> float:
    """``(perm[index mod N] + u) / N``: the uniform of ``decision`` for sequence ``index``, where ``N`` is
    the split's size and ``perm`` a permutation of ``0..N-1`` drawn per (seed, split, decision, block of
    ``N`` indices). Over a block, ``#{i: result_i < share}`` is ``floor(share * N)`` or ``ceil(...)``."""
    size = max(int(getattr(cfg.splits, split)), 1)
    block, position = divmod(index, size)
    entropy = [cfg.seed, 100 + SPLIT_CODES[split], STRATIFIED.index(decision), block]
    perm = np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy))).permutation(size)
    return float((perm[position] + u) / size)


def plan_sequence(cfg: SynthConfig, split: str, index: int) -> SequencePlan:
    """Draw the plan of sequence ``index`` of ``split`` (deterministic in ``cfg.seed``)."""
    if split not in SPLIT_CODES:
        raise ValueError(f"split must be one of {tuple(SPLIT_CODES)}, got {split!r}")
    plan_ss, label_ss, vis_ss, ir_ss = np.random.SeedSequence([cfg.seed, SPLIT_CODES[split], index]).spawn(4)
    rng = np.random.Generator(np.random.PCG64(plan_ss))
    a, p, m = cfg.attributes, cfg.presence, cfg.motion
    n = int(rng.integers(cfg.n_frames[0], cfg.n_frames[1] + 1))
    cams = sample_rig(cfg, rng)
    (u_tc, u_tier, u_li, u_lr, u_fm, u_sv, u_abs, u_ovm, u_kind, u_len, u_round) = rng.random(11)
    u_tc, u_li, u_lr, u_fm, u_sv, u_abs = (
        stratified_uniform(cfg, split, index, decision, u)
        for decision, u in zip(STRATIFIED, (u_tc, u_li, u_lr, u_fm, u_sv, u_abs), strict=True)
    )
    li_gain, li_noise = rng.uniform(*a.li_gain), rng.uniform(*a.li_noise_std)
    n_bursts = int(rng.integers(m.fm_bursts[0], m.fm_bursts[1] + 1))
    burst_frames = rng.integers(m.fm_burst_frames[0], m.fm_burst_frames[1] + 1, size=m.fm_bursts[1])
    burst_speed = rng.uniform(*m.fm_burst_speed, size=m.fm_bursts[1])

    weights = np.asarray(a.tc_tier_weights, dtype=np.float64)
    tier = TIER_NAMES[int(np.searchsorted(np.cumsum(weights) / weights.sum(), u_tier, side="right"))]
    conditions = Conditions(
        tc_tier=tier if u_tc < a.tc else None,
        li=bool(u_li < a.li),
        li_gain=float(li_gain),
        li_noise_std=float(li_noise),
        lr=bool(u_lr < a.lr),
        fm=bool(u_fm < a.fm),
        sv=bool(u_sv < a.sv),
    )

    absent_vis, absent_ir = 1.0 - p.visible, 1.0 - p.infrared
    both = p.shared * min(absent_vis, absent_ir)
    only_vis, only_ir = absent_vis - both, absent_ir - both
    jitter = 1.0 + p.length_jitter * (2.0 * u_len - 1.0)
    absence, length = None, 0
    if u_abs < p.ov_share and only_vis + only_ir > 0:
        absence = "ov"
        length = _stochastic_round((only_vis + only_ir) * n / p.ov_share * jitter, u_round)
    elif p.ov_share <= u_abs < p.ov_share + p.oc_share and both > 0:
        absence = "oc"
        length = _stochastic_round(both * n / p.oc_share * jitter, u_round)
    bursts = (
        tuple((int(burst_frames[i]), float(burst_speed[i])) for i in range(n_bursts)) if conditions.fm else ()
    )
    request = EventRequest(
        absence=absence if length >= 1 else None,
        length=length,
        ov_modality="visible" if u_ovm * (only_vis + only_ir) < only_vis else "infrared",
        oc_kind="cloud" if u_kind < p.oc_cloud_share else "tower",
        bursts=bursts,
    )
    traj = plan_trajectory(cfg, cams, n, request, sv=conditions.sv, lr=conditions.lr, rng=rng)
    cap, _ = speed_limits(cfg, cams)
    scene = sample_scene(cfg, cams, n, traj, cap, rng)
    return SequencePlan(
        cfg,
        split,
        index,
        n,
        cams,
        conditions,
        request,
        traj,
        scene,
        label_ss,
        {"visible": vis_ss, "infrared": ir_ss},
    )


def plan_labels(plan: SequencePlan) -> tuple[dict[str, ModalityLabels], dict]:
    """Per-modality labels and the sidecar row of ``plan``."""
    rng = np.random.Generator(np.random.PCG64(plan.label_seed))
    labels = {}
    for modality in MODALITIES:
        cam = plan.cams[modality]
        labels[modality] = modality_labels(plan.cfg, plan.traj, cam, occluder_alpha(plan.scene, cam), rng)
    cond = plan.conditions
    return labels, measure_attributes(plan.cfg, labels, cond.tc_tier, cond.li, cond.lr)


def generate_sequence(cfg: SynthConfig, split: str, index: int, *, render: bool = True) -> SynthSequence:
    """Plan, label and (with ``render``) render one sequence in memory. ``render=False`` is the fast
    labels-only path; its labels equal the rendered path's exactly."""
    plan = plan_sequence(cfg, split, index)
    labels, attributes = plan_labels(plan)
    frames = None
    if render:
        frames = {m: np.stack(list(RENDERERS[m](plan))) for m in MODALITIES}
    return SynthSequence(plan, labels, attributes, frames)
