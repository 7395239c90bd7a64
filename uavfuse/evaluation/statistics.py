"""Paired comparisons with intervals and corrected verdicts: the one implementation behind every
conclusion the project draws (the main report's differences, the robustness and detect-track findings).

**Resampling.** The unit is the sequence (frames within a sequence are not independent), paired across
the two arms and crossed with the training seeds: each of B replicates draws the sequences with
replacement and, independently, the seeds with replacement (multinomial counts, from a generator seeded
by ``StatsConfig.seed``, the sequence count and the sequence set's name, so a comparison's replicates do
not depend on which other comparisons are made). A replicate's estimate is the mean over the drawn seeds
of each seed's difference a − b, the metric recomputed on the drawn sequences:

- Acc is a mean of per-sequence values (:func:`sequence_mean`): the estimate is the mean of a − b over
  the drawn (seed, sequence) cells;
- mIoU is a ratio of per-sequence sums (:class:`SequenceRatio`: Σ IoU of emitted present frames over the
  present frames), recomputed on the drawn sequences;
- AP@0.5 is a pooled ranking over frames and does not decompose by sequence (:class:`PooledAP`): each
  frame carries its sequence's draw count as a weight and COCO's 101-point AP is recomputed per
  replicate (weights 1 give exactly :func:`uavfuse.metrics.average_precision_from_iou`).

A contrast is a signed sum of such arms (``a − b``; a difference of differences across two sequence
sets, e.g. two data sets, draws each set's sequences independently and shares the seed draw). The
interval is the bootstrap's percentile interval at 1 − α (unadjusted).

**Verdicts.** A p-value per comparison (two-sided), adjusted over the family of comparisons one table
or findings section states (Holm, or Benjamini–Hochberg; ``q`` is the adjusted value). p comes from the
bootstrap distribution itself only where B ≥ 20·m/α (so that the smallest reachable p, 2/(B + 1), can
pass the correction), otherwise from its normal approximation, z = mean / bootstrap standard error.
*better* / *worse*: q < α and the interval excludes 0 (a is higher / lower than b); else *equivalent*
when the interval lies inside ±``margin``; else *inconclusive*.

Own implementation: scipy's ``bootstrap`` resamples one index (no crossed seed × sequence design and no
weighted AP), and neither scipy nor numpy has Holm's correction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Protocol

import numpy as np

from uavfuse.errors import ConfigError
from uavfuse.metrics.detection import COCO_RECALL_THRESHOLDS

if TYPE_CHECKING:
    import pandas as pd

VERDICTS = ("better", "worse", "equivalent", "inconclusive")
CORRECTIONS = ("holm", "bh")
COLUMNS = ("mean", "ci_lo", "ci_hi", "se", "p", "q", "verdict")
FAMILY_COLUMNS = (*COLUMNS, "n_seeds", "n_sequences")  # the columns of Family.table, in order
_AP_CHUNK = 256  # replicates per AP block: bounds memory at 256 × frames floats


@dataclass
class StatsConfig:
    """The statistics of every comparison (the ``stats`` group): significance level ``alpha`` (the
    interval is at 1 − α), equivalence ``margin`` (± on the metric's scale), bootstrap ``replicates``
    and generator ``seed``, and the multiplicity ``correction`` (``holm`` or ``bh``)."""

    alpha: float = 0.05
    margin: float = 0.01
    replicates: int = 4000
    seed: int = 0
    correction: str = "holm"

    def __post_init__(self) -> None:
        if not 0.0 < float(self.alpha) < 1.0:
            raise ConfigError(f"stats.alpha must be in (0, 1), got {self.alpha!r}")
        if not float(self.margin) >= 0.0:
            raise ConfigError(f"stats.margin must be >= 0, got {self.margin!r}")
        if isinstance(self.replicates, bool) or int(self.replicates) < 100:
            raise ConfigError(f"stats.replicates must be an int >= 100, got {self.replicates!r}")
        if self.correction not in CORRECTIONS:
            raise ConfigError(f"stats.correction must be one of {CORRECTIONS}, got {self.correction!r}")


def stats_config(node) -> StatsConfig:
    """:class:`StatsConfig` from a config node (a mapping with its keys), checked."""
    return StatsConfig(**{k: node[k] for k in ("alpha", "margin", "replicates", "seed", "correction")})


class Resampler:
    """The replicates' draw counts: ``sequences(n, name)`` int [B, n] and ``seeds(n)`` int [B, n], each a
    multinomial draw of n items with replacement per replicate, fixed by (seed, n, name)."""

    def __init__(self, config: StatsConfig) -> None:
        self.config = config
        self._cache: dict[tuple, np.ndarray] = {}
        self._replicated: dict[int, tuple[Arm, np.ndarray]] = {}

    @property
    def replicates(self) -> int:
        return int(self.config.replicates)

    def _counts(self, n: int, tag: tuple) -> np.ndarray:
        key = (n, *tag)
        if key not in self._cache:
            entropy = [int(self.config.seed), n, *(int(b) for b in "/".join(map(str, tag)).encode())]
            rng = np.random.default_rng(entropy)
            self._cache[key] = rng.multinomial(n, np.full(n, 1.0 / n), size=self.replicates)
        return self._cache[key]

    def sequences(self, n: int, name: str = "") -> np.ndarray:
        return self._counts(n, ("sequences", name))

    def seeds(self, n: int) -> np.ndarray:
        return self._counts(n, ("seeds",))

    def replicated(self, arm: Arm) -> np.ndarray:
        """``arm.replicated`` under this resampler's draw of its sequence set, computed once per arm object
        (an arm in several contrasts, e.g. the better single stream, is resampled once)."""
        if id(arm) not in self._replicated:  # the arm is kept with its value, so its id stays its own
            counts = self.sequences(arm.n_sequences, arm.sequences)
            self._replicated[id(arm)] = (arm, arm.replicated(counts))
        return self._replicated[id(arm)][1]


class Arm(Protocol):
    """One arm's metric per training seed: ``seeds`` (the seed ids, one per row), ``sequences`` (the name
    of the sequence set it is scored on) and ``n_sequences``; ``observed()`` float [S] on all sequences,
    ``replicated(counts)`` float [S, B] under each replicate's sequence draw counts int [B, n_sequences]."""

    seeds: tuple[int, ...]
    sequences: str

    @property
    def n_sequences(self) -> int: ...

    def observed(self) -> np.ndarray: ...

    def replicated(self, counts: np.ndarray) -> np.ndarray: ...


def _ratio(num: np.ndarray, den: np.ndarray, counts: np.ndarray | None) -> np.ndarray:
    """Σ_q c_q num_sq / Σ_q c_q den_sq per seed (and replicate when ``counts`` [B, Q] is given)."""
    valid = np.isfinite(num) & np.isfinite(den)
    num, den = np.where(valid, num, 0.0), np.where(valid, den, 0.0)
    if counts is None:
        top, bottom = num.sum(axis=1), den.sum(axis=1)
    else:
        top, bottom = num @ counts.T, den @ counts.T
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(bottom > 0, top / bottom, np.nan)


@dataclass(frozen=True)
class SequenceRatio:
    """A metric that is a ratio of per-sequence sums: ``num``, ``den`` float [S, Q] (NaN: no value)."""

    seeds: tuple[int, ...]
    num: np.ndarray
    den: np.ndarray
    sequences: str = ""

    @property
    def n_sequences(self) -> int:
        return self.num.shape[1]

    def observed(self) -> np.ndarray:
        return _ratio(self.num, self.den, None)

    def replicated(self, counts: np.ndarray) -> np.ndarray:
        return _ratio(self.num, self.den, counts)


def sequence_mean(seeds: Sequence[int], values: np.ndarray, sequences: str = "") -> SequenceRatio:
    """A metric that is the plain mean of per-sequence ``values`` float [S, Q] (Anti-UAV Acc; NaN
    sequences left out)."""
    values = np.asarray(values, dtype=float)
    return SequenceRatio(tuple(seeds), values, np.where(np.isfinite(values), 1.0, np.nan), sequences)


@dataclass(frozen=True)
class SeedFrames:
    """One seed's scored candidates for AP: ``sequence`` int [F] (0 … Q − 1), ``score`` float [F],
    ``hit`` bool [F] (IoU ≥ 0.5 with its source GT), and ``present`` float [Q] (present frames, the GT)."""

    sequence: np.ndarray
    score: np.ndarray
    hit: np.ndarray
    present: np.ndarray

    @cached_property
    def ranked(self) -> tuple[np.ndarray, np.ndarray]:
        """(sequence, hit) by descending score, ties in frame order (the AP's stable sort)."""
        order = np.argsort(-np.asarray(self.score, dtype=float), kind="stable")
        return np.asarray(self.sequence)[order], np.asarray(self.hit, dtype=float)[order]


def weighted_ap(hit: np.ndarray, weights: np.ndarray, n_gt: np.ndarray) -> np.ndarray:
    """COCO 101-point AP per row of ``weights`` float [B, F] (each ranked candidate counted that many
    times; ``hit`` float [F] by descending score), ``n_gt`` float [B]: float [B] (NaN where n_gt = 0).
    A candidate block of weight w is w tied copies; with weights 1 this is
    :func:`uavfuse.metrics.average_precision_from_iou` at IoU 0.5."""
    rows, frames = weights.shape
    out = np.full(rows, np.nan)
    has_gt = n_gt > 0
    if frames == 0:
        out[has_gt] = 0.0
        return out
    tp = np.cumsum(weights * hit, axis=1)
    count = np.cumsum(weights, axis=1)
    precision = np.divide(tp, count, out=np.zeros_like(tp), where=count > 0)
    envelope = np.maximum.accumulate(precision[:, ::-1], axis=1)[:, ::-1]
    recall = np.divide(tp, n_gt[:, None], out=np.zeros_like(tp), where=has_gt[:, None])
    offset = 2.0 * np.arange(rows)[:, None]  # recall ≤ 1: rows stay sorted end to end
    flat = (recall + offset).ravel()
    idx = np.searchsorted(flat, (COCO_RECALL_THRESHOLDS[None, :] + offset).ravel(), side="left")
    idx = idx.reshape(rows, -1) - frames * np.arange(rows)[:, None]
    read = np.take_along_axis(envelope, np.minimum(idx, frames - 1), axis=1)
    ap = np.where(idx < frames, read, 0.0).mean(axis=1)
    out[has_gt] = ap[has_gt]
    return out


@dataclass(frozen=True)
class PooledAP:
    """AP@0.5 pooled over frames, per seed (:class:`SeedFrames` each, all on the same Q sequences)."""

    seeds: tuple[int, ...]
    frames: tuple[SeedFrames, ...]
    sequences: str = ""

    @property
    def n_sequences(self) -> int:
        return len(self.frames[0].present)

    def _one(self, seed: SeedFrames, counts: np.ndarray) -> np.ndarray:
        sequence, hit = seed.ranked
        out = np.empty(len(counts))
        for start in range(0, len(counts), _AP_CHUNK):
            block = counts[start : start + _AP_CHUNK].astype(float)
            out[start : start + _AP_CHUNK] = weighted_ap(hit, block[:, sequence], block @ seed.present)
        return out

    def observed(self) -> np.ndarray:
        ones = np.ones((1, self.n_sequences))
        return np.array([self._one(s, ones)[0] for s in self.frames])

    def replicated(self, counts: np.ndarray) -> np.ndarray:
        return np.stack([self._one(s, counts) for s in self.frames])


@dataclass(frozen=True)
class Estimate:
    """A contrast's observed mean over seeds, its percentile interval, the bootstrap standard error and
    distribution (float [B]), and the number of seeds and sequences it rests on."""

    mean: float
    ci_lo: float
    ci_hi: float
    se: float
    replicates: np.ndarray = field(repr=False)
    n_seeds: int = 0
    n_sequences: int = 0


def estimate(terms: Sequence[tuple[float, Arm]], resampler: Resampler) -> Estimate:
    """The contrast Σ sign · arm (e.g. ``[(1, a), (-1, b)]``), paired by seed; the arms on one sequence set
    share its draw, and every arm shares the seed draw (module docs)."""
    seeds = terms[0][1].seeds
    if any(arm.seeds != seeds for _, arm in terms):
        raise ValueError(f"arms of one contrast must list the same seeds, got {[a.seeds for _, a in terms]}")
    observed = sum(sign * arm.observed() for sign, arm in terms)
    replicated = sum(sign * resampler.replicated(arm) for sign, arm in terms)
    valid = np.isfinite(observed)
    if not valid.any():
        nan = float("nan")
        return Estimate(nan, nan, nan, nan, np.full(resampler.replicates, nan), 0, terms[0][1].n_sequences)
    draws = resampler.seeds(len(seeds)) * valid[None, :]
    cells = np.isfinite(replicated.T)
    weight = np.where(cells, draws, 0)
    total = weight.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        dist = np.where(total > 0, (weight * np.where(cells, replicated.T, 0.0)).sum(axis=1) / total, np.nan)
    level = 100.0 * resampler.config.alpha / 2.0
    finite = dist[np.isfinite(dist)]
    lo, hi = np.percentile(finite, [level, 100.0 - level]) if finite.size else (np.nan, np.nan)
    se = float(np.std(finite, ddof=1)) if finite.size > 1 else float("nan")
    n_sequences = max(arm.n_sequences for _, arm in terms)
    return Estimate(
        float(observed[valid].mean()), float(lo), float(hi), se, dist, int(valid.sum()), n_sequences
    )


def bootstrap_p_allowed(config: StatsConfig, m: int) -> bool:
    """Whether p is read from the bootstrap distribution itself for a family of ``m``: B ≥ 20·m/α."""
    return int(config.replicates) >= 20 * m / float(config.alpha)


def p_value(est: Estimate, from_bootstrap: bool) -> float:
    """Two-sided p of ``mean = 0``: from the bootstrap distribution, min(1, 2·min((1 + #{t ≤ 0}),
    (1 + #{t ≥ 0})) / (B + 1)), or from its normal approximation, 2·(1 − Φ(|mean| / se))."""
    if not np.isfinite(est.mean):
        return float("nan")
    if from_bootstrap:
        t = est.replicates[np.isfinite(est.replicates)]
        tail = min((t <= 0).sum(), (t >= 0).sum())
        return float(min(1.0, 2.0 * (1 + tail) / (t.size + 1)))
    if not est.se > 0:
        return 1.0 if est.mean == 0 else 0.0
    return math.erfc(abs(est.mean) / est.se / math.sqrt(2.0))


def adjust(p: Sequence[float], correction: str) -> np.ndarray:
    """Adjusted p-values of one family (NaN entries are not part of it): Holm's step-down or
    Benjamini–Hochberg's step-up, each capped at 1."""
    p = np.asarray(p, dtype=float)
    out = np.full(p.shape, np.nan)
    index = np.flatnonzero(np.isfinite(p))
    m = index.size
    if m == 0:
        return out
    order = index[np.argsort(p[index], kind="stable")]
    ranked = p[order]
    if correction == "holm":
        q = np.maximum.accumulate((m - np.arange(m)) * ranked)
    elif correction == "bh":
        q = np.minimum.accumulate((m * ranked / np.arange(1, m + 1))[::-1])[::-1]
    else:
        raise ConfigError(f"stats.correction must be one of {CORRECTIONS}, got {correction!r}")
    out[order] = np.minimum(q, 1.0)
    return out


def verdict(ci_lo: float, ci_hi: float, q: float, config: StatsConfig) -> str:
    """better / worse / equivalent / inconclusive (module docs); ``not measured`` without an interval."""
    if not (np.isfinite(ci_lo) and np.isfinite(ci_hi)):
        return "not measured"
    if np.isfinite(q) and q < config.alpha and ci_lo > 0:
        return "better"
    if np.isfinite(q) and q < config.alpha and ci_hi < 0:
        return "worse"
    if -config.margin <= ci_lo and ci_hi <= config.margin:
        return "equivalent"
    return "inconclusive"


@dataclass(frozen=True)
class Family:
    """One family's verdict columns (:data:`COLUMNS` plus ``n_seeds, n_sequences``) in the order of its
    comparisons, the family size ``m`` and where its p-values came from."""

    table: pd.DataFrame
    m: int
    p_source: str


def decide(estimates: Sequence[Estimate], config: StatsConfig) -> Family:
    """p, q (adjusted over these comparisons, one family) and the verdict of each estimate."""
    import pandas as pd  # here, so that the config schema (which holds StatsConfig) loads no pandas

    m = sum(np.isfinite(e.mean) for e in estimates)
    from_bootstrap = bootstrap_p_allowed(config, m)
    p = [p_value(e, from_bootstrap) for e in estimates]
    q = adjust(p, config.correction)
    table = pd.DataFrame(
        {
            "mean": [e.mean for e in estimates],
            "ci_lo": [e.ci_lo for e in estimates],
            "ci_hi": [e.ci_hi for e in estimates],
            "se": [e.se for e in estimates],
            "p": p,
            "q": q,
            "verdict": [verdict(e.ci_lo, e.ci_hi, qi, config) for e, qi in zip(estimates, q, strict=True)],
            "n_seeds": [e.n_seeds for e in estimates],
            "n_sequences": [e.n_sequences for e in estimates],
        }
    )
    return Family(table, m, "bootstrap distribution" if from_bootstrap else "normal approximation")


def compare(contrasts: Sequence[Sequence[tuple[float, Arm]]], config: StatsConfig) -> Family:
    """:func:`estimate` of each contrast with one :class:`Resampler`, then :func:`decide` as one family."""
    resampler = Resampler(config)
    return decide([estimate(terms, resampler) for terms in contrasts], config)


def scheme(config: StatsConfig, family: Family, what: str = "comparisons") -> str:
    """The caption sentence stating how the intervals and verdicts of ``family`` were made."""
    level = round(100 * (1 - config.alpha))
    correction = "Holm" if config.correction == "holm" else "Benjamini–Hochberg"
    p_how = (
        "from the bootstrap distribution"
        if family.p_source == "bootstrap distribution"
        else "from the normal approximation of the bootstrap distribution (z = mean / bootstrap s.e.)"
    )
    return (
        f"Paired two-way bootstrap over sequences and training seeds (B = {config.replicates} replicates, "
        f"each drawing the sequences and, independently, the seeds with replacement; generator seed "
        f"{config.seed}); {level} % percentile intervals, unadjusted. p {p_how}, {correction}-adjusted "
        f"over the m = {family.m} {what} of this family (q). better / worse: q < {config.alpha:g} and the "
        f"interval excludes 0; equivalent: the interval inside ±{config.margin:g}; otherwise inconclusive."
    )


def describe(label: str, row, digits: int = 3) -> str:
    """``label = +0.004 [−0.006, +0.013], inconclusive`` from a row with :data:`COLUMNS` (one template for
    every sentence that states a comparison)."""
    if row["verdict"] == "not measured" or not np.isfinite(row["mean"]):
        return f"{label}: not measured"
    f = f"{{:+.{digits}f}}"
    q = "" if not np.isfinite(row["q"]) else f", q = {row['q']:.2g}"
    return (
        f"{label} = {f.format(row['mean'])} [{f.format(row['ci_lo'])}, {f.format(row['ci_hi'])}], "
        f"{row['verdict']}{q}"
    )
