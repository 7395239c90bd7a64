"""``uavfuse detect`` end to end against the bench's model-only batch-1 cost, measured in one run.

Run: ``.venv/bin/python benchmarks/bench_detect.py [--study default] [--seed 0] [--frames 300] [--repeats 3]``
(from the project root; ``UAVFUSE_ROOT`` as for ``make run``).

The detectors are the study's trained evidential-stage networks of ``--seed`` when its artifacts exist,
else random networks of the study's architecture (the cost does not depend on the weights: the model
runs every anchor and selection reads the top one). The input is a video pair of ``--frames`` paired
frames written from the study's test split (``mp4v``, the split's frame rate). Measured, all on this
machine in this process:

- ``model``: the bench's ``forward`` stage for ``dbf`` in latency mode (batch 1, both networks, batch norm
  folded; :func:`uavfuse.bench.run_bench`), median over ``--bench-repeats`` iterations;
- ``bench e2e``: the bench's whole batch-1 iteration (detect's steps: decode and letterbox, preprocess,
  forward, record columns, fusion), no overlap between stages;
- ``detect``: :func:`uavfuse.streaming.run.run_detect` on the pair at batch 1 (decoding in a reader
  thread, drawing and writing in a writer thread), with and without ``annotated.mp4``; median of
  ``--repeats`` runs.

Printed: frames/s and ms per paired frame for each, and the cost ratio detect ÷ model (target ≤ 1.3).
A script, not a test.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import cv2
import torch
from hydra import compose, initialize_config_dir

from uavfuse.bench import cycle_batches, open_sources, run_bench
from uavfuse.config import register_configs, stream_cfg
from uavfuse.data import AntiUAVDataset
from uavfuse.data.stream import resolve_img_size
from uavfuse.detector import YOLOv5
from uavfuse.detector.precision import cpu_summary
from uavfuse.fusion.methods import Method
from uavfuse.streaming.inputs import open_videos
from uavfuse.streaming.pipeline import Rule, StreamingDetector
from uavfuse.streaming.run import run_detect
from uavfuse.workflow.networks import baseline_model, load_stage_model
from uavfuse.workflow.trained import MissingTrainedError, TrainedSeed
from uavfuse.workflow.training import parse_settings

CONF = Path(__file__).resolve().parents[1] / "conf"
MODALITIES = ("visible", "infrared")


def study_networks(study, seed: int) -> tuple[dict[str, YOLOv5], str]:
    """The study's trained detectors of ``seed`` (its manifest), or random ones of its architecture."""
    try:
        trained = TrainedSeed.open(study.paths.artifacts, study.study, seed)
        nets = {m: load_stage_model(trained.detector(m)) for m in MODALITIES}
        return nets, f"trained (study {study.study} seed {seed})"
    except MissingTrainedError:
        model = parse_settings(stream_cfg(study, MODALITIES[0])).model
        nets = {m: baseline_model(model, None, gaussian=True, evidential=True).eval() for m in MODALITIES}
        return nets, f"random, architecture of study {study.study} (no trained study found)"


def write_pair(
    detector: StreamingDetector, dataset: AntiUAVDataset, frames: int, folder: Path
) -> dict[str, Path]:
    """A video pair of ``frames`` paired frames from the split's sequences, in order, read as the bench
    reads them."""
    fps = dataset[0].track("infrared").stream.fps or 25.0
    batches = cycle_batches(detector, open_sources(dataset, MODALITIES), MODALITIES, 1)
    paths = {m: folder / f"{m}.mp4" for m in MODALITIES}
    writers = {}
    for _ in range(frames):
        originals = next(batches)[1].originals
        for m in MODALITIES:
            frame = originals[m][0]
            if m not in writers:
                fourcc = cv2.VideoWriter_fourcc(*"mp4v")
                writers[m] = cv2.VideoWriter(str(paths[m]), fourcc, fps, frame.shape[1::-1])
            writers[m].write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    batches.close()
    for writer in writers.values():
        writer.release()
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", default="default")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--bench-repeats", type=int, default=60)
    args = parser.parse_args()

    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        study = compose(config_name="config", overrides=[f"experiment={args.study}"])
    models, origin = study_networks(study, args.seed)
    dataset = AntiUAVDataset(Path(study.data.root).expanduser(), "test")
    sizes = {m: resolve_img_size(m, (study.img_size or {}).get(m)) for m in MODALITIES}
    print(f"CPU: {cpu_summary()}, {torch.get_num_threads()} torch threads")
    print(f"detectors: {origin}; inputs {sizes}")

    bench = run_bench(
        models,
        dataset.root,
        img_size={m: list(hw) for m, hw in sizes.items()},
        batch_size=1,
        warmup=5,
        repeats=args.bench_repeats,
        methods=("dbf",),
    )
    stages = bench.stages[(bench.stages["mode"] == "latency") & (bench.stages["method"] == "dbf")]
    model_ms = float(stages.set_index("stage").at["forward", "ms_per_frame"])
    bench_ms = float(bench.table.at["dbf", "ms_latency"])

    detector = StreamingDetector(
        models, sizes, conf_thres=float(study.model.conf_thres), device=torch.device("cpu")
    )
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        source = open_videos(write_pair(detector, dataset, args.frames, folder))
        rule = Rule(Method("dbf"), 0.5)
        run_detect(source, detector, rule, folder / "warmup", video=False, progress=False)
        timings = {}
        for video in (True, False):
            fps = [
                run_detect(source, detector, rule, folder / f"out{r}", video=video, progress=False)["fps"][
                    "end_to_end"
                ]
                for r in range(args.repeats)
            ]
            timings[video] = statistics.median(fps)

    print(f"{args.frames} paired frames, batch 1, method dbf")
    print(f"{'':28s} {'frames/s':>9s} {'ms/frame':>9s} {'÷ model':>8s}")
    rows = [
        ("model (bench forward)", 1e3 / model_ms),
        ("bench e2e (no overlap)", 1e3 / bench_ms),
        ("detect, annotated.mp4", timings[True]),
        ("detect, video=false", timings[False]),
    ]
    for name, fps in rows:
        print(f"{name:28s} {fps:9.1f} {1e3 / fps:9.2f} {(1e3 / fps) / model_ms:8.2f}")
    print("target: detect's cost ≤ 1.3 × the model's")


if __name__ == "__main__":
    main()
