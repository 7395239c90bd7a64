"""``make gpu-check``: the study's GPU path in a few minutes on a CUDA machine; a device mismatch fails it.

Run: ``.venv/bin/python benchmarks/gpu_check.py [--workdir DIR] [--repeats 20]`` (``make gpu-check``). Steps,
each in its own folder under ``--workdir`` (default a temporary one), each printing its result:

1. **smoke study on the GPU** at the paper experiment's precision: ``uavfuse run experiment=smoke trainer=gpu
   train.precision=auto`` (train every stage of both streams, records, fusion, evaluation, bench, report).
   Checked: every detector stage trained at a mixed precision (``bf16-mixed`` or ``16-mixed``, never the CPU's
   ``32-true``), and the report's efficiency table names this GPU as the bench's device.
2. **one-GPU DDP**: ``uavfuse train experiment=smoke trainer=ddp trainer.devices=1 seeds=[0]`` (the
   distributed code path, one process), then **inference to records** on its weights: ``uavfuse infer``
   with the same settings. Checked: the stages trained at a mixed precision, records of every split exist.
3. **efficiency bench at the paper's input sizes**: YOLOv5s with both heads per stream (``model=yolov5s``,
   untrained: the cost does not depend on the weights), IR 512×640 and RGB 640×640, batch 1 and the paper
   experiment's throughput batch (``bench.batch_size``), on a small paper-preset synthetic test split
   (visible 1920×1080, infrared 640×512; decoding is part of the end-to-end time), in fp32 and, where the
   GPU supports it, under bf16 autocast. Checked: the bench ran on this GPU. Printed: fps per method and
   mode, and the dual / single cost ratio, beside the study's 80 (single stream) / 39 (dual stream) fps
   on an A100.

Without a CUDA device it stops at once with exit status 1. Any failed step or check ends it with status 1,
naming the step. A script, not a test (CI has no GPU): the CPU tests guard the same code paths.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import torch
from hydra import compose, initialize_config_dir

from uavfuse.bench import device_name, run_bench
from uavfuse.config import register_configs
from uavfuse.workflow.networks import STAGE_HEADS, baseline_model
from uavfuse.workflow.training import parse_settings

CONF = Path(__file__).resolve().parents[1] / "conf"
UAVFUSE = Path(sys.executable).with_name("uavfuse")
MIXED = ("bf16-mixed", "16-mixed")
DETECTOR_STAGES = ("baseline", "gaussian", "evidential")
STUDY_FPS = {"single": 80.0, "dual": 39.0}  # the study's A100 figures (Table 7)


class CheckFailed(RuntimeError):
    """A step of the check failed; the message names it."""


def uavfuse(root: Path, *args: str) -> None:
    """Run ``uavfuse <args>`` with ``UAVFUSE_ROOT=root`` in ``root``; its output streams through."""
    env = {**os.environ, "UAVFUSE_ROOT": str(root)}
    root.mkdir(parents=True, exist_ok=True)
    done = subprocess.run([str(UAVFUSE), *args], cwd=root, env=env)
    if done.returncode != 0:
        raise CheckFailed(f"`uavfuse {' '.join(args)}` exited with status {done.returncode}")


def stage_precisions(root: Path) -> dict[str, str]:
    """``<stage>/<key>`` → the precision each detector-stage artifact under ``root`` trained at."""
    found = {}
    for stage in DETECTOR_STAGES:
        for meta in sorted((root / "artifacts" / stage).glob("*/meta.json")):
            found[f"{stage}/{meta.parent.name}"] = json.loads(meta.read_text())["result"]["precision"]
    return found


def check_mixed(root: Path, step: str) -> str:
    precisions = stage_precisions(root)
    if not precisions:
        raise CheckFailed(f"{step}: no detector-stage artifact under {root / 'artifacts'}")
    wrong = {k: p for k, p in precisions.items() if p not in MIXED}
    if wrong:
        raise CheckFailed(f"{step}: stages trained at {wrong}, not at a GPU mixed precision {MIXED}")
    return ", ".join(sorted(set(precisions.values())))


def smoke_study(work: Path, *overrides: str) -> None:
    root = work / "smoke"
    uavfuse(root, "run", "experiment=smoke", "trainer=gpu", "train.precision=auto", *overrides)
    print(f"[gpu-check] smoke study: every stage trained at {check_mixed(root, 'smoke study')}")
    table = root / "reports" / "smoke" / "tables" / "tab7_efficiency.csv"
    if not table.is_file():
        raise CheckFailed(f"smoke study: no efficiency table at {table}")
    devices = set(pd.read_csv(table)["device"].dropna()) - {""}
    if devices != {torch.cuda.get_device_name(0)}:
        raise CheckFailed(f"smoke study: the bench ran on {sorted(devices)}, not on this GPU ({table})")


def ddp_and_records(work: Path, *overrides: str) -> None:
    root = work / "ddp"
    args = (
        "experiment=smoke",
        "trainer=ddp",
        "trainer.devices=1",
        "seeds=[0]",
        "stream_workers=1",  # one process group at a time
        "train.precision=auto",
        *overrides,
    )
    uavfuse(root, "train", *args)
    print(f"[gpu-check] one-GPU DDP: every stage trained at {check_mixed(root, 'DDP run')}")
    uavfuse(root, "infer", *args)
    records = sorted((root / "artifacts" / "records").rglob("records.parquet"))
    if len(records) < 6:  # 3 splits x 2 streams
        raise CheckFailed(f"inference: {len(records)} record files under {root / 'artifacts'}, expected 6")
    print(f"[gpu-check] records on the GPU: {len(records)} files")


def paper_bench(work: Path, repeats: int, device: torch.device) -> None:
    data = work / "paper_data"
    uavfuse(
        work,
        "data",
        "synth",
        "synth=paper",
        f"out={data}",
        "synth.splits={train: 1, val: 1, test: 2}",
        "synth.n_frames=[40, 40]",
    )
    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=["experiment=paper", f"data.root={data}", "trainer=gpu"])
    settings = parse_settings(cfg)
    heads = STAGE_HEADS["evidential"]
    models = {m: baseline_model(settings.model, None, **heads) for m in ("infrared", "visible")}
    bf16_modes = (False, True) if device.type == "cpu" or torch.cuda.is_bf16_supported() else (False,)
    for bf16 in bf16_modes:
        result = run_bench(
            models,
            data,
            img_size={"infrared": [512, 640], "visible": [640, 640]},
            device=device,
            batch_size=int(cfg.bench.batch_size),
            warmup=5,
            repeats=repeats,
            bf16=bf16,
        )
        if result.device != device_name(device):
            raise CheckFailed(f"bench ran on {result.device!r}, not on {device_name(device)!r}")
        label = "bf16 autocast" if bf16 else "fp32"
        batches = f"batch 1 / {cfg.bench.batch_size}"
        print(f"[gpu-check] bench, paper input sizes ({result.input_hw}), {label}, {batches}:")
        print(result.table[["params", "gflops", "fps_latency", "fps_throughput"]].round(1).to_string())
        single = result.table.loc[["ir", "rgb"], "fps_latency"].mean()
        dual = result.table.drop(index=["ir", "rgb"])["fps_latency"].mean()
        print(
            f"[gpu-check] batch-1 fps: single stream {single:.1f} (study {STUDY_FPS['single']:.0f}), "
            f"fused {dual:.1f} (study {STUDY_FPS['dual']:.0f}); dual / (IR + RGB) cost "
            f"{result.dual_single_ratio:.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, help="where each step writes (default: a temporary folder)")
    parser.add_argument("--repeats", type=int, default=20, help="timed iterations per method and mode")
    args = parser.parse_args()
    if not torch.cuda.is_available():
        print("[gpu-check] no CUDA device visible to torch: this check needs one", file=sys.stderr)
        raise SystemExit(1)
    props = torch.cuda.get_device_properties(0)
    print(
        f"[gpu-check] {props.name}, {props.total_memory / 2**30:.0f} GiB, torch {torch.__version__}, "
        f"CUDA {torch.version.cuda}, bf16 {'yes' if torch.cuda.is_bf16_supported() else 'no'}"
    )
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = (args.workdir or Path(tmp)).resolve()
        try:
            smoke_study(work)
            ddp_and_records(work)
            paper_bench(work, args.repeats, torch.device("cuda", torch.cuda.current_device()))
        except CheckFailed as failed:
            print(f"[gpu-check] FAILED: {failed}", file=sys.stderr)
            raise SystemExit(1) from None
    print(f"[gpu-check] passed in {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
