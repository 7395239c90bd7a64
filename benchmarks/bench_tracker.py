"""The tracker's per-frame cost for both architectures, measured in one run on this machine.

Run: ``.venv/bin/python benchmarks/bench_tracker.py [--study default] [--steps 30]`` (from the project root).

``detector``: the CPU demo's tracker on the study's YOLOv5 P3 layers (template 64, search 128, 9×9);
``resnet50``: SiamCAR's own (ResNet-50, adjust layers, CAR towers; template 127, search 255, 25×25). Both
with random weights (the cost does not depend on them) and every head. Timed: one
:meth:`uavfuse.tracker.runtime.StreamTracker.step` (crop, network, peak, state update) on 640×512 frames,
with the peak's opinion and with the verification head's (one more backbone pass), median over
``--steps`` after 3 warm-up steps; the detect-track loop runs one step per stream and frame. Printed: ms
per step and each architecture's cost over the demo's. A script, not a test.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from uavfuse.config import register_configs, stream_cfg
from uavfuse.detector.precision import cpu_summary
from uavfuse.tracker.runtime import StreamTracker
from uavfuse.workflow.networks import baseline_model, tracker_network
from uavfuse.workflow.training import parse_settings

CONF = Path(__file__).resolve().parents[1] / "conf"
FRAME = (512, 640)  # H, W: the thermal stream's native size
BOX = np.array([300.0, 240.0, 48.0, 28.0])  # the benchmark's median infrared box, x y w h


def step_ms(net, verification: str, steps: int) -> float:
    """Median ms of one tracker step on random frames around a fixed box."""
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (*FRAME, 3), dtype=np.uint8) for _ in range(4)]
    tracker = StreamTracker(net, torch.device("cpu"), verification)
    times = []
    for i in range(steps + 3):
        tracker.start(frames[0], BOX)  # the same search region every step
        started = time.perf_counter()
        tracker.step(frames[1 + i % 3])
        times.append(time.perf_counter() - started)
    return 1000 * statistics.median(times[3:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default="default")
    parser.add_argument("--steps", type=int, default=30)
    args = parser.parse_args()
    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        study = compose(config_name="config", overrides=[f"experiment={args.study}"])
    model = parse_settings(stream_cfg(study, "infrared")).model
    detector = baseline_model(model, None, gaussian=True, evidential=True).eval()
    print(f"CPU: {cpu_summary()}, {torch.get_num_threads()} torch threads")
    rows = {}
    for backbone in ("detector", "resnet50"):
        torch.manual_seed(0)
        net = tracker_network(backbone, detector).eval()
        rows[backbone] = {v: step_ms(net, v, args.steps) for v in ("peak", "verify")}
    base = rows["detector"]["peak"]
    print(f"{'backbone':<10} {'peak ms':>9} {'verify ms':>10} {'÷ demo peak':>12}")
    for backbone, ms in rows.items():
        print(f"{backbone:<10} {ms['peak']:>9.1f} {ms['verify']:>10.1f} {ms['peak'] / base:>12.1f}")


if __name__ == "__main__":
    main()
