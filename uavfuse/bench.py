"""The efficiency table (DESIGN.md §4 "Efficiency", §5 table 7): params, GFLOPs and end-to-end FPS per method.

**Cost of a method.** ``ir`` / ``rgb`` run one stream; every fused method runs both streams, plus the gate
MLP for ``gated``. Parameters are ``count_parameters`` sums (heads included: the system needs them).
GFLOPs (= 2 × MACs) are :func:`uavfuse.detector.flops` per stream at its network input H×W, summed over
the streams; for ``gated`` the gate MLP's two linear layers are added, counted the same way (160 FLOPs a
frame for 4→16→1). The fusion operators, DMS selection and the output gate are elementwise work of a few
tens of FLOPs per frame; like batch norm and activations in ``flops`` they are not counted (≈ 0 GFLOPs).

**End-to-end FPS.** The frames → decision code timed is ``uavfuse detect``'s:
:class:`uavfuse.streaming.pipeline.StreamingDetector`'s steps, whose composition is its ``decide_batch``. One
*iteration* takes one paired frame (batch-1 latency, frame by frame as a streaming system would) or
``batch_size`` paired frames (batched throughput) of the streams the method needs (``required_modalities``:
one network for ``ir`` / ``rgb``) through the stages of :data:`STAGES`:

- ``decode``: the next batch from ``StreamingDetector.read`` (``uavfuse.streaming.reader``: each stream's
  frames decoded, letterboxed to its network input, batched as uint8), on the split's sequences opened as
  ``detect`` opens a sequence folder (``open_sequence``), cycling through them in order, each method on its
  own reader (so every method sees the same frames); each sequence is read up to a whole number of
  batches, so every batch is full. ``detect`` reads in a thread ahead of the detector; here the reader
  runs in the timing thread, so that decoding is timed and overlaps nothing;
- ``preprocess``: the uint8 images copied to the device, ImageNet-normalised there, channels last;
- ``forward``: one network per stream, batch norm folded into its convolutions, float32, optionally under
  bf16 autocast;
- ``postprocess``: each stream's record columns (``output_records``: the selected detection, box and
  variances mapped back to original pixels, as numpy arrays on the host);
- ``fusion``: ``StreamingDetector.fuse``: the live pairing, the method
  (:func:`uavfuse.fusion.methods.apply_method`, the code the evaluation runs, on the host) and its output
  gate at θ_cls = ``theta``. ``detect``'s per-frame conflict and Acc counts are outputs of the command,
  not part of the decision, and are not timed.

Everything runs under ``torch.inference_mode``; on CUDA each stage boundary calls ``torch.cuda.synchronize``
before the clock (``time.perf_counter``) is read. Every method first runs ``warmup`` untimed iterations per
mode; then ``repeats`` timed iterations run round-robin over the methods, so all methods see the same machine
state. Per method and mode the median iteration time gives ``fps = frames per iteration / median time``;
per-stage costs are medians too.

**Summary scalars** (batch-1 latency mode, from the same run): ``dual_single_ratio`` = dual-stream time per
frame ÷ (IR time + RGB time per frame) and ``dual_slowest_ratio`` = dual ÷ the slower single stream, the
dual-stream time being the mean of the fused methods' median times; ``fusion_time_share`` = the largest, over
fused methods and both modes, of median fusion time ÷ median iteration time (in [0, 1], since the fusion
time of an iteration never exceeds its total).

The gate MLP's weights do not change the cost; without a trained gate an untrained ``GateMLP()`` is timed.
"""

from __future__ import annotations

import copy
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from uavfuse.data.dataset import AntiUAVDataset, PairingWarning
from uavfuse.data.stream import resolve_img_size
from uavfuse.detector import YOLOv5, count_parameters, flops, resolve_device
from uavfuse.detector.model import NETWORK_STRIDE
from uavfuse.errors import ConfigError, DatasetError
from uavfuse.evidential import GateMLP
from uavfuse.fusion.methods import (
    FUSION_ORDER,
    METHODS,
    STREAM_METHODS,
    Method,
    method_modalities,
    required_modalities,
)
from uavfuse.names import SHORT_NAMES
from uavfuse.streaming.inputs import PairedInput, open_sequence
from uavfuse.streaming.pipeline import Fused, Rule, StreamingDetector
from uavfuse.streaming.reader import PairedBatch

STAGES = ("decode", "preprocess", "forward", "postprocess", "fusion")
MODES = ("latency", "throughput")
TABLE_COLUMNS = (
    "params",
    "gflops",
    "input_hw",
    "fps_latency",
    "fps_throughput",
    "ms_latency",
    "ms_throughput",
    "fusion_share_latency",
    "fusion_share_throughput",
)


def _short(modality: str) -> str:
    return SHORT_NAMES.get(modality, modality)


def describe_hw(hw: Mapping[str, tuple[int, int]], streams: Sequence[str] | None = None) -> str:
    """Network input sizes of ``streams`` (default: all of ``hw``) as text, H×W, IR first, then RGB, then
    any other modality by name: ``"IR 512x640, RGB 640x640"``."""
    names = tuple(hw) if streams is None else tuple(streams)
    known = tuple(SHORT_NAMES)
    order = sorted(names, key=lambda m: (known.index(m) if m in known else len(known), m))
    return ", ".join(f"{_short(m)} {hw[m][0]}x{hw[m][1]}" for m in order)


# --- params and GFLOPs ------------------------------------------------------------------------------------
def _gate_gflops(gate: nn.Module) -> float:
    """GFLOPs of the gate on one frame (K = 2 beliefs per stream), counted like ``detector.flops``."""
    num_classes = getattr(gate, "num_classes", 2)
    param = next(gate.parameters())
    b = torch.zeros(1, num_classes, dtype=param.dtype, device=param.device)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        gate(b, b)
    return counter.get_total_flops() / 1e9


def measure_models(
    models: Mapping[str, YOLOv5],
    hw: Mapping[str, tuple[int, int]],
    *,
    gate: nn.Module | None = None,
    methods: Sequence[str] = METHODS,
) -> pd.DataFrame:
    """Parameters and GFLOPs per method (index = method, in ``methods`` order).

    ``models``: ``{modality: YOLOv5}``; ``hw``: ``{modality: (H, W)}`` network input of each stream. Columns
    ``params`` (int, parameter elements), ``gflops`` (float, one frame per stream, 2 × MACs) and
    ``input_hw`` (e.g. ``"IR 512x640, RGB 640x640"``). Fused methods = the sum of their streams, plus
    the ``gate`` (default ``GateMLP()``) for ``gated``; see the module docs for what is counted.
    """
    gate = GateMLP() if gate is None else gate
    params: dict[str, int] = {}
    gflops: dict[str, float] = {}
    rows = {}
    for method in methods:
        streams = method_modalities(method, tuple(models))
        needed = required_modalities(method, tuple(models))
        if any(m not in models or m not in hw for m in needed):
            raise ConfigError(
                f"method {method!r} needs a model and an input size for {list(needed)}; "
                f"got models {sorted(models)}, sizes {sorted(hw)}"
            )
        for m in streams:
            if m not in params:
                params[m], gflops[m] = count_parameters(models[m]), flops(models[m], tuple(hw[m]))
        row_params = sum(params[m] for m in streams)
        row_gflops = sum(gflops[m] for m in streams)
        if method == "gated":
            row_params += count_parameters(gate)
            row_gflops += _gate_gflops(gate)
        rows[method] = {"params": row_params, "gflops": row_gflops, "input_hw": describe_hw(hw, streams)}
    return pd.DataFrame.from_dict(rows, orient="index")[["params", "gflops", "input_hw"]]


# --- the streaming loop, stage by stage --------------------------------------------------------------------
def open_sources(dataset: AntiUAVDataset, streams: Sequence[str]) -> list[PairedInput]:
    """Every sequence of ``dataset`` as ``detect`` opens a sequence folder (``open_sequence``; pairing
    warnings silenced: the paired range is read either way); a sequence without one of ``streams`` is a
    DatasetError."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PairingWarning)
        sources = [open_sequence(seq.path) for seq in dataset]
    for seq, source in zip(dataset, sources, strict=True):
        lacking = [m for m in streams if m not in source.streams]
        if lacking:
            raise DatasetError(f"{seq.path}: no {' or '.join(lacking)} stream to decode")
    return sources


def cycle_batches(
    detector: StreamingDetector, sources: Sequence[PairedInput], streams: Sequence[str], batch_size: int
) -> Iterator[tuple[str, PairedBatch]]:
    """Endless ``(sequence name, batch)`` of ``batch_size`` paired frames of ``streams``, read by
    ``detector.read`` from each source in turn, starting over after the last: each source's frames up to
    a whole number of batches, so every batch is full."""
    if all(source.num_frames < batch_size for source in sources):
        raise DatasetError(f"no sequence has {batch_size} paired frames to decode")
    while True:
        for source in sources:
            whole = replace(source, num_frames=source.num_frames - source.num_frames % batch_size)
            reader = detector.read(whole, batch_size, streams)
            try:
                for batch in reader:
                    yield source.name, batch
            finally:
                reader.close()


class _Clock:
    """Seconds since the previous reading, synchronising CUDA first so queued kernels are counted."""

    def __init__(self, device: torch.device) -> None:
        self._cuda = device.type == "cuda"
        self._device = device
        self._last = self._now()

    def _now(self) -> float:
        if self._cuda:
            torch.cuda.synchronize(self._device)
        return time.perf_counter()

    def lap(self) -> float:
        now = self._now()
        elapsed, self._last = now - self._last, now
        return elapsed


def time_iteration(
    detector: StreamingDetector, batches: Iterator[tuple[str, PairedBatch]], rule: Rule, bf16: bool = False
) -> tuple[np.ndarray, Fused]:
    """The next batch of ``batches`` through ``detector``'s steps under ``rule``: seconds per stage
    (:data:`STAGES`) float64 [5], and the batch fused (what ``decide_batch`` decides on it)."""
    laps = np.empty(len(STAGES))
    amp = torch.autocast(detector.device.type, dtype=torch.bfloat16) if bf16 else nullcontext()
    clock = _Clock(detector.device)
    name, batch = next(batches)
    laps[0] = clock.lap()
    images = detector.preprocess(batch)
    laps[1] = clock.lap()
    with amp:
        outputs = detector.forward(images)
    laps[2] = clock.lap()
    records = detector.postprocess(batch, outputs)
    laps[3] = clock.lap()
    fused = detector.fuse(name, records, rule)
    laps[4] = clock.lap()
    return laps, fused


def measure(
    detector: StreamingDetector,
    sources: Sequence[PairedInput],
    rules: Mapping[str, Rule],
    batch_size: int,
    warmup: int,
    repeats: int,
    bf16: bool = False,
) -> dict[str, np.ndarray]:
    """``warmup`` untimed iterations per method (the keys of ``rules``), then ``repeats`` timed ones
    round-robin over the methods, each method on its own reader of only the streams it needs (so every
    method sees the same frames): ``{method: seconds float64[repeats, len(STAGES)]}``."""
    streams = tuple(detector.models)
    readers = {
        method: cycle_batches(detector, sources, required_modalities(method, streams), batch_size)
        for method in rules
    }
    try:
        with torch.inference_mode():
            for method, rule in rules.items():
                for _ in range(warmup):
                    time_iteration(detector, readers[method], rule, bf16)
            timings = {method: np.empty((repeats, len(STAGES))) for method in rules}
            for r in range(repeats):
                for method, rule in rules.items():
                    timings[method][r] = time_iteration(detector, readers[method], rule, bf16)[0]
    finally:
        for reader in readers.values():
            reader.close()
    return timings


def summarise_timings(timings: Mapping[str, np.ndarray], frames_per_iteration: int) -> pd.DataFrame:
    """Per method (index) from ``{method: seconds [repeats, len(STAGES)]}``: ``fps`` = frames per iteration ÷
    median iteration time, ``ms_per_frame`` = median iteration time ÷ frames (ms), ``fusion_share`` =
    median fusion time ÷ median iteration time, and ``ms_<stage>`` = the stage's median ÷ frames (ms)."""
    rows = {}
    for method, seconds in timings.items():
        seconds = np.asarray(seconds, dtype=np.float64)
        if seconds.ndim != 2 or seconds.shape[1] != len(STAGES) or seconds.shape[0] < 1:
            raise ValueError(
                f"timings of {method!r} must be [repeats >= 1, {len(STAGES)}], got {seconds.shape}"
            )
        total = float(np.median(seconds.sum(axis=1)))
        stage = np.median(seconds, axis=0)
        rows[method] = {
            "fps": frames_per_iteration / total,
            "ms_per_frame": 1e3 * total / frames_per_iteration,
            "fusion_share": float(stage[STAGES.index("fusion")] / total),
            **{f"ms_{s}": 1e3 * float(v) / frames_per_iteration for s, v in zip(STAGES, stage, strict=True)},
        }
    return pd.DataFrame.from_dict(rows, orient="index")


def dual_stream_ratios(ms_per_frame: Mapping[str, float]) -> tuple[float, float]:
    """(dual ÷ (IR + RGB), dual ÷ max(IR, RGB)) from per-method time per frame; dual = the mean over the
    fused methods present. NaN when ``ir``, ``rgb`` or every fused method is missing."""
    fused = [v for m, v in ms_per_frame.items() if m not in STREAM_METHODS]
    if not fused or "ir" not in ms_per_frame or "rgb" not in ms_per_frame:
        return float("nan"), float("nan")
    dual = float(np.mean(fused))
    ir, rgb = ms_per_frame["ir"], ms_per_frame["rgb"]
    return dual / (ir + rgb), dual / max(ir, rgb)


# --- the benchmark ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BenchResult:
    """What ``run_bench`` measured. ``table``: index = method, columns :data:`TABLE_COLUMNS` (``ms_*``: median
    milliseconds per frame; ``fusion_share_*``: median fusion ÷ median iteration time). ``stages``: one row
    per (method, mode, stage) with ``ms_per_frame``. ``device``: "cpu" or the CUDA device name; ``input_hw``:
    e.g. "IR 512x640, RGB 640x640"; ``settings``: the run's knobs (batch size, repeats, threads, …)."""

    table: pd.DataFrame
    stages: pd.DataFrame
    dual_single_ratio: float
    dual_slowest_ratio: float
    fusion_time_share: float
    device: str
    input_hw: str
    settings: dict[str, Any] = field(default_factory=dict)

    def metrics(self) -> dict[str, float]:
        """MLflow metrics: ``<method>/<column>`` for the numeric table columns and the summary scalars;
        non-finite values (a ratio without both single streams) are left out."""
        out = {
            f"{method}/{column}": float(row[column])
            for method, row in self.table.iterrows()
            for column in TABLE_COLUMNS
            if column != "input_hw"
        }
        out.update(
            dual_single_ratio=self.dual_single_ratio,
            dual_slowest_ratio=self.dual_slowest_ratio,
            fusion_time_share=self.fusion_time_share,
        )
        return {k: v for k, v in out.items() if np.isfinite(v)}


def device_name(device: torch.device) -> str:
    """``"cpu"`` or the CUDA device's name (e.g. ``"NVIDIA A100-SXM4-40GB"``)."""
    return torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"


def _model(model: YOLOv5, modality: str) -> YOLOv5:
    if not isinstance(model, YOLOv5):
        raise ConfigError(f"the {modality} model must be a YOLOv5, got {type(model)}")
    net = copy.deepcopy(model)
    if not (net.config["gaussian"] and net.config["evidential"]):
        raise ConfigError(
            f"the {modality} model needs Gaussian and evidential heads (an evidential-stage network): "
            "fusion consumes its opinion and σ̂²"
        )
    return net


def _positive_int(name: str, value: int, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ConfigError(f"bench {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def run_bench(
    models: Mapping[str, YOLOv5],
    root: str | Path,
    *,
    split: str = "test",
    img_size: Mapping[str, Sequence[int] | None] | None = None,
    device: str | torch.device = "cpu",
    batch_size: int = 8,
    warmup: int = 3,
    repeats: int = 10,
    methods: Sequence[str] = METHODS,
    gate: nn.Module | None = None,
    lam: float = 1.0,
    encoding: str = "vacuous",
    theta: float = 0.5,
    conf_thres: float = 0.25,
    bf16: bool = False,
    threads: int | None = None,
) -> BenchResult:
    """Params, GFLOPs and end-to-end FPS (batch-1 latency and ``batch_size`` throughput) of ``methods``.

    ``models``: ``{modality: YOLOv5}`` with both heads, for every stream the methods need (copied, never
    moved); frames come from ``AntiUAVDataset(root, split)``;
    ``img_size``: ``{modality: [H, W] or None}`` (None = the study's IR 512×640, RGB 640×640); ``gate``: the
    gate MLP (default an untrained ``GateMLP()``). ``lam``, ``encoding``, ``theta`` and
    ``conf_thres`` configure the fusion and post-processing that are timed; ``threads`` sets torch's CPU
    threads for the run (restored afterwards; None = as they are). See the module docs.
    """
    methods = tuple(methods)
    if not methods:
        raise ConfigError("bench needs at least one method")
    for method in methods:
        method_modalities(method, FUSION_ORDER)
    batch_size = _positive_int("batch_size", batch_size, 1)
    warmup = _positive_int("warmup", warmup, 0)
    repeats = _positive_int("repeats", repeats, 1)
    needed = sorted({m for method in methods for m in required_modalities(method, FUSION_ORDER)})
    missing = [m for m in needed if m not in models]
    if missing:
        raise ConfigError(f"methods {list(methods)} need models for {missing}; got {sorted(models)}")
    dev = resolve_device(device)
    img_size = dict(img_size or {})
    hw = {m: resolve_img_size(m, img_size.get(m)) for m in needed}
    for m, (h, w) in hw.items():
        if h % NETWORK_STRIDE or w % NETWORK_STRIDE:
            raise ConfigError(f"img_size of {m} must be multiples of {NETWORK_STRIDE} (H, W), got {(h, w)}")
    nets = {m: _model(models[m], m) for m in needed}
    gate_net = (GateMLP() if gate is None else copy.deepcopy(gate)).cpu().eval()  # fusion runs on the host
    efficiency = measure_models(nets, hw, gate=gate_net, methods=methods)

    threads = None if threads is None else _positive_int("threads", threads, 1)
    sources = open_sources(AntiUAVDataset(root, split), needed)
    detector = StreamingDetector(nets, hw, conf_thres=conf_thres, device=dev, copy=False)
    rules = {method: Rule(Method(method, lam, encoding), theta, gate_net) for method in methods}
    previous_threads = torch.get_num_threads()
    try:
        if threads is not None:
            torch.set_num_threads(threads)
        used_threads = torch.get_num_threads()
        summary = {
            mode: summarise_timings(measure(detector, sources, rules, batch, warmup, repeats, bf16), batch)
            for mode, batch in zip(MODES, (1, batch_size), strict=True)
        }
    finally:
        torch.set_num_threads(previous_threads)

    table = efficiency.copy()
    for mode, s in summary.items():
        table[f"fps_{mode}"] = s["fps"]
        table[f"ms_{mode}"] = s["ms_per_frame"]
        table[f"fusion_share_{mode}"] = s["fusion_share"]
    stages = pd.DataFrame(
        [
            {
                "method": method,
                "mode": mode,
                "stage": stage,
                "ms_per_frame": float(s.at[method, f"ms_{stage}"]),
            }
            for mode, s in summary.items()
            for method in methods
            for stage in STAGES
        ]
    )
    fused = [m for m in methods if m not in STREAM_METHODS]
    shares = [table.at[m, f"fusion_share_{mode}"] for m in fused for mode in MODES]
    ratio_sum, ratio_max = dual_stream_ratios(summary["latency"]["ms_per_frame"].to_dict())
    settings = {
        "split": split,
        "batch_size": batch_size,
        "warmup": warmup,
        "repeats": repeats,
        "bf16": bool(bf16),
        "threads": used_threads,
        "lambda": float(lam),
        "encoding": encoding,
        "theta": float(theta),
        "conf_thres": float(conf_thres),
        "frames_root": str(Path(root).expanduser().resolve()),
    }
    return BenchResult(
        table=table[list(TABLE_COLUMNS)],
        stages=stages,
        dual_single_ratio=ratio_sum,
        dual_slowest_ratio=ratio_max,
        fusion_time_share=float(max(shares)) if shares else float("nan"),
        device=device_name(dev),
        input_hw=describe_hw(hw),
        settings=settings,
    )
