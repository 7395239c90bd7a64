"""``uavfuse detect``'s start: from the command to its first processed frame, phase by phase.

Run: ``.venv/bin/python benchmarks/bench_detect_startup.py [--study default] [--seed 0] [--repeats 5]``
(from the project root; ``UAVFUSE_ROOT`` as for ``make run``).

The command runs as a user runs it, a fresh process each time (``uavfuse detect sequence=<clip> study=...
video=false device=cpu``) on a 36-frame RGB-T sequence in the Anti-UAV layout at the study's camera sizes
(the study's synthetic generator, one test sequence, written to a temporary folder). Its detectors are the
study's trained ones of ``--seed`` (θ_cls ``auto``, read from the manifest) when the study was trained, else
random networks of the study's architecture passed as ``weights.*`` files (θ_cls 0.5): the start costs the
same. Phases (medians over ``--repeats`` runs):

- ``python``: the interpreter's start and ``import uavfuse`` (a ``python -c "import uavfuse"`` process);
- ``imports``, ``config``, ``weights``: the command's own ``summary.json`` ``startup_seconds`` (its imports
  and Hydra's parse of the command line; the input and the study's config; networks, θ and gate on the
  device);
- ``first batch``: ``first_batch_seconds`` (readers started, first frames decoded, first forward pass).

Printed: each phase in seconds, their sum (the command to its first processed frame; target ≤ 4 s), the
whole command's wall time and, for scale, a process that only imports torch (the floor of any PyTorch
command on this machine). A script, not a test.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from uavfuse.config import register_configs
from uavfuse.data.synth import generate_dataset
from uavfuse.data.synth.config import SplitSizes, as_synth_config
from uavfuse.detector.precision import cpu_summary
from uavfuse.workflow.networks import baseline_model
from uavfuse.workflow.trained import MissingTrainedError, TrainedSeed
from uavfuse.workflow.training import parse_settings

CONF = Path(__file__).resolve().parents[1] / "conf"
UAVFUSE = Path(sys.executable).with_name("uavfuse")
MODALITIES = ("visible", "infrared")
CLIP_FRAMES = 36
TARGET_S = 4.0


def clip(study, folder: Path) -> Path:
    """One test sequence of ``CLIP_FRAMES`` paired frames from the study's synthetic generator."""
    synth = as_synth_config(study.dataset.synth)
    synth = dataclasses.replace(synth, splits=SplitSizes(0, 0, 1), n_frames=[CLIP_FRAMES, CLIP_FRAMES])
    generate_dataset(synth, folder, progress=False)
    return next((folder / "test").iterdir())


def detector_args(study, seed: int, folder: Path) -> tuple[list[str], str]:
    """The command's detector options, and what they are: the trained study's, else random weight files."""
    try:
        TrainedSeed.open(study.paths.artifacts, study.study, seed).detector(MODALITIES[0])
        return [f"seed={seed}", "theta_cls=auto"], f"trained (study {study.study} seed {seed}, θ auto)"
    except MissingTrainedError:
        model = parse_settings(study).model
        args = ["theta_cls=0.5"]
        for m in MODALITIES:
            path = folder / f"{m}.pt"
            torch.save(baseline_model(model, None, gaussian=True, evidential=True).state_dict(), path)
            args.append(f"weights.{m}={path}")
        return args, f"random weight files of study {study.study}'s architecture (no trained study)"


def timed(command: list[str]) -> float:
    """Wall seconds of ``command`` (a ``CalledProcessError`` with its output when it fails)."""
    started = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True, text=True)
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default="default")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        study = compose(config_name="config", overrides=[f"experiment={args.study}"])
    print(f"CPU: {cpu_summary()}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sequence = clip(study, folder / "data")
        options, origin = detector_args(study, args.seed, folder)
        print(f"detectors: {origin}; input {sequence.name}, {CLIP_FRAMES} paired frames")
        command = [str(UAVFUSE), "detect", f"sequence={sequence}", f"study={args.study}", *options]
        command += ["video=false", "device=cpu", f"out={folder / 'out'}"]
        phases: dict[str, list[float]] = {"python": [], "imports": [], "config": [], "weights": []}
        phases.update({"first batch": [], "command (wall)": [], "import torch alone": []})
        for _ in range(args.repeats):
            phases["python"].append(timed([sys.executable, "-c", "import uavfuse"]))
            phases["import torch alone"].append(timed([sys.executable, "-c", "import torch"]))
            try:
                phases["command (wall)"].append(timed(command))
            except subprocess.CalledProcessError as err:
                raise SystemExit(f"uavfuse detect failed:\n{err.stderr}") from None
            summary = json.loads((folder / "out" / "summary.json").read_text())
            for name, seconds in summary["startup_seconds"].items():
                phases[name].append(seconds)
            phases["first batch"].append(summary["first_batch_seconds"])
    medians = {name: statistics.median(values) for name, values in phases.items()}
    print(f"median of {args.repeats} runs, seconds:")
    to_first = 0.0
    for name, seconds in medians.items():
        if name == "command (wall)":
            print(f"  {'command → first frame':22s} {to_first:6.2f}  (target ≤ {TARGET_S:g})")
        elif name != "import torch alone":
            to_first += seconds
        print(f"  {name:22s} {seconds:6.2f}")


if __name__ == "__main__":
    main()
