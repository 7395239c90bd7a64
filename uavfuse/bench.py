"""The efficiency table (DESIGN.md §4 "Efficiency", §5 table 7): params, GFLOPs and end-to-end FPS per method.

**Cost of a method.** ``ir`` / ``rgb`` run one stream; every fused method runs both streams, plus the gate
MLP for ``gated``. Parameters are ``count_parameters`` sums (heads included: the system needs them).
GFLOPs (= 2 × MACs) are :func:`uavfuse.detector.flops` per stream at its network input H×W, summed over
the streams; for ``gated`` the gate MLP's two linear layers are added, counted the same way (160 FLOPs a
frame for 4→16→1). The fusion operators, DMS selection and the output gate are elementwise work of a few
tens of FLOPs per frame; like batch norm and activations in ``flops`` they are not counted (≈ 0 GFLOPs).

**End-to-end FPS.** One *iteration* processes one frame (batch-1 latency, frame by frame as a streaming system
would) or ``batch_size`` frames per stream (batched throughput) through the stages of :data:`STAGES`:
``decode`` (the next frame(s) of each stream the method needs, decoded from the dataset's videos by
``Sequence.frames``, cycling through the split's sequences in order, each stream on its own reader, so paired
alignment is not kept, which does not change the cost), ``preprocess`` (letterbox to the stream's input size,
copy to the device, ImageNet normalisation there, channels-last), ``forward`` (one network per stream, batch
norm folded into its convolutions, channels-last as in record inference, float32, optionally bf16 autocast),
``postprocess`` (``select_detection``: the selected detection, box and variances mapped back to original
pixels) and ``fusion``
(:func:`uavfuse.fusion.methods.decide`, the code the evaluation runs: the streams' opinions, the method's
operator, DMS selection and the output gate, vectorised in torch over the batch on the device). Everything
runs under ``torch.inference_mode``; on CUDA each stage boundary calls ``torch.cuda.synchronize`` before the
clock (``time.perf_counter``) is read. Every method first runs ``warmup`` untimed iterations per mode; then
``repeats`` timed iterations run round-robin over the methods, so all methods see the same machine state. Per
method and mode the median iteration time gives ``fps = frames per iteration / median time``; per-stage costs
are medians too.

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
from collections.abc import Iterator, Mapping, Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
import torch
from torch import Tensor, nn
from torch.utils.flop_counter import FlopCounterMode

from uavfuse.data.dataset import AntiUAVDataset, check_modality
from uavfuse.data.letterbox import letterbox
from uavfuse.data.stream import normalise_images, resolve_img_size, to_image_tensor
from uavfuse.detector import YOLOv5, count_parameters, flops, inference_copy, resolve_device, select_detection
from uavfuse.detector.model import NETWORK_STRIDE
from uavfuse.detector.postprocess import FrameDetections
from uavfuse.errors import ConfigError, DatasetError
from uavfuse.evidential import GateMLP
from uavfuse.fusion.methods import (
    FUSION_ORDER,
    METHODS,
    STREAM_METHODS,
    Method,
    StreamOutputs,
    decide,
    method_modalities,
    required_modalities,
)
from uavfuse.names import SHORT_NAMES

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


# --- fusion on the device ---------------------------------------------------------------------------------
def as_stream_outputs(detections: FrameDetections) -> StreamOutputs:
    """A stream's selected detections (``select_detection``) as the fusion's per-frame inputs."""
    d = detections
    return StreamOutputs(d.detected, d.box_xywh, d.objectness, d.belief, d.uncertainty, d.sigma2)


# --- frames in, network inputs out ------------------------------------------------------------------------
def cycle_frames(dataset: AntiUAVDataset, modality: str) -> Iterator[np.ndarray]:
    """Endless H×W×3 uint8 RGB frames of ``modality``: every sequence's paired range ``0 … num_frames − 1``
    in dataset order, decoded lazily (``Sequence.frames``), starting over after the last sequence."""
    check_modality(modality)
    while True:
        count = 0
        for seq in dataset:
            for frame in seq.frames(modality, 0, seq.num_frames):
                count += 1
                yield frame
        if count == 0:
            raise DatasetError(f"{dataset.root / dataset.split}: no {modality} frames to decode")


class NetworkInputs(NamedTuple):
    """A preprocessed batch on the device: images float32 [B, 3, H, W]; ratio, pad float32 [B, 2] from
    ``letterbox``; orig_shape (H, W) of the frames when they all share one (the box clip), else None."""

    images: Tensor
    ratio: Tensor
    pad: Tensor
    orig_shape: tuple[int, int] | None


def preprocess(frames: Sequence[np.ndarray], hw: tuple[int, int], device: torch.device) -> NetworkInputs:
    """Letterbox each H×W×3 uint8 RGB frame to ``hw`` = (H, W), move it to ``device`` and normalise it
    there (ImageNet), channels last, as record inference does."""
    boxed = [letterbox(frame, hw, auto=False) for frame in frames]
    images = normalise_images(to_image_tensor(np.stack([b[0] for b in boxed])).to(device))
    images = images.contiguous(memory_format=torch.channels_last)  # the layout record inference feeds
    ratio = torch.tensor([b[1] for b in boxed], dtype=torch.float32, device=device)
    pad = torch.tensor([b[2] for b in boxed], dtype=torch.float32, device=device)
    shapes = {frame.shape[:2] for frame in frames}
    return NetworkInputs(images, ratio, pad, shapes.pop() if len(shapes) == 1 else None)


# --- timing -----------------------------------------------------------------------------------------------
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


@dataclass
class StreamingPipeline:
    """Decode → preprocess → forward → post-process → fuse, per method; see the module docs."""

    models: Mapping[str, YOLOv5]
    hw: Mapping[str, tuple[int, int]]
    sources: Mapping[str, Iterator[np.ndarray]]
    device: torch.device
    gate: nn.Module | None = None
    lam: float = 1.0
    encoding: str = "vacuous"
    theta: float = 0.5
    conf_thres: float = 0.25
    bf16: bool = False

    def iteration(self, method: str, batch: int) -> np.ndarray:
        """``batch`` frames per stream through ``method`` once: seconds per stage (:data:`STAGES`) [5]."""
        streams = required_modalities(method, tuple(self.models))
        laps = np.empty(len(STAGES))
        amp = torch.autocast(self.device.type, dtype=torch.bfloat16) if self.bf16 else nullcontext()
        clock = _Clock(self.device)
        frames = {m: [next(self.sources[m]) for _ in range(batch)] for m in streams}
        laps[0] = clock.lap()
        inputs = {m: preprocess(frames[m], self.hw[m], self.device) for m in streams}
        laps[1] = clock.lap()
        with amp:
            outputs = {m: self.models[m](inputs[m].images) for m in streams}
        laps[2] = clock.lap()
        detections = {
            m: select_detection(
                outputs[m],
                self.models[m],
                conf_thres=self.conf_thres,
                ratio=inputs[m].ratio,
                pad=inputs[m].pad,
                orig_shape=inputs[m].orig_shape,
            )
            for m in streams
        }
        laps[3] = clock.lap()
        streams = {m: as_stream_outputs(d) for m, d in detections.items()}
        decide(Method(method, self.lam, self.encoding), streams, gate=self.gate).emitted(self.theta)
        laps[4] = clock.lap()
        return laps

    def measure(self, methods: Sequence[str], batch: int, warmup: int, repeats: int) -> dict[str, np.ndarray]:
        """``warmup`` untimed iterations per method, then ``repeats`` timed ones round-robin over ``methods``:
        ``{method: seconds float64[repeats, len(STAGES)]}``."""
        with torch.inference_mode():
            for method in methods:
                for _ in range(warmup):
                    self.iteration(method, batch)
            timings = {method: np.empty((repeats, len(STAGES))) for method in methods}
            for r in range(repeats):
                for method in methods:
                    timings[method][r] = self.iteration(method, batch)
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
    gate_net = GateMLP() if gate is None else copy.deepcopy(gate)
    efficiency = measure_models(nets, hw, gate=gate_net, methods=methods)

    threads = None if threads is None else _positive_int("threads", threads, 1)
    dataset = AntiUAVDataset(root, split)
    sources = {m: cycle_frames(dataset, m) for m in needed}
    pipeline = StreamingPipeline(
        models={m: inference_copy(net).to(dev, memory_format=torch.channels_last) for m, net in nets.items()},
        hw=hw,
        sources=sources,
        device=dev,
        gate=gate_net.to(dev).eval(),
        lam=lam,
        encoding=encoding,
        theta=theta,
        conf_thres=conf_thres,
        bf16=bf16,
    )
    previous_threads = torch.get_num_threads()
    try:
        if threads is not None:
            torch.set_num_threads(threads)
        used_threads = torch.get_num_threads()
        summary = {
            "latency": summarise_timings(pipeline.measure(methods, 1, warmup, repeats), 1),
            "throughput": summarise_timings(
                pipeline.measure(methods, batch_size, warmup, repeats), batch_size
            ),
        }
    finally:
        torch.set_num_threads(previous_threads)
        for source in sources.values():
            source.close()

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
