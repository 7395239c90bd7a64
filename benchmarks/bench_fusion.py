"""Time every fusion method on 100,000 paired frames of synthetic records, and check it against ``fuse()``.

Run: ``.venv/bin/python benchmarks/bench_fusion.py [--sequences 100] [--frames 1000] [--repeats 3]``.

Synthetic records (random opinions, detections, boxes and variances that pass
``uavfuse.records.schema.validate_records``) for val and test, ``sequences × frames`` paired frames each.
Prints, in seconds (median of ``--repeats``, ``time.perf_counter``): ``apply_method`` on val for every method
of ``METHODS`` × λ ∈ {0.25, 0.5, 1, 2, 4} (λ matters for dbf / dbf_doc only; all run for the table), and the
full evaluation ``evaluate_method`` on val + test with θ_cls calibrated (``auto``), per method at λ = 1.
Then the largest absolute difference between the records-level fusion and ``uavfuse.evidential.fuse``
called frame by frame on the first 1,000 frames, per belief-fusion method and λ. A script, not a test.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import pandas as pd
import torch

from uavfuse.evaluation import evaluate_method
from uavfuse.evidential import GateMLP, Opinion, fuse
from uavfuse.fusion.methods import BELIEF_FUSION, METHODS, Method, apply_method, stream_opinions
from uavfuse.records.paired import PairedFrames, pair_records
from uavfuse.records.schema import ATTRIBUTES, TC_TIERS, validate_records

LAMBDAS = (0.25, 0.5, 1.0, 2.0, 4.0)
FRAME_SIZE = {"infrared": (640, 512), "visible": (1920, 1080)}  # (W, H) of the Anti-UAV cameras
CHECK_FRAMES = 1000
DISPLAY = ("display.width", 200, "display.max_columns", None)


def make_records(modality: str, n_seq: int, n_frames: int, rng: np.random.Generator) -> pd.DataFrame:
    """One stream's records (schema of ``uavfuse.records.schema``): target present in ~95 % of frames,
    detected in ~90 %, evidence Gamma-distributed (UAV-leaning where present), boxes near the GT."""
    n = n_seq * n_frames
    width, height = FRAME_SIZE[modality]
    names = np.array([f"seq_{i:04d}" for i in range(n_seq)])
    present = rng.random(n) < 0.95
    size = rng.uniform(6, 60, (n, 2))
    corner = rng.uniform(0, 1, (n, 2)) * (np.array([width, height]) - size)
    gt = np.where(present[:, None], np.column_stack([corner, size]), np.nan)
    detected = rng.random(n) < 0.9
    jitter = rng.normal(0, 2, (n, 4)) * np.array([1, 1, 0.2, 0.2])
    box = np.column_stack([corner, size]) + jitter
    box[:, 2:] = np.abs(box[:, 2:]) + 1
    box = np.where(detected[:, None], box, np.nan)
    evidence = np.column_stack(
        [rng.gamma(2.0, np.where(present, 8.0, 1.0)), rng.gamma(2.0, np.where(present, 1.0, 8.0))]
    )
    evidence = np.where(detected[:, None], evidence, 0.0)
    strength = evidence.sum(axis=1) + 2
    belief = evidence / strength[:, None]
    objectness = np.where(detected, rng.uniform(0.25, 1.0, n), np.nan)
    var = np.where(detected[:, None], rng.lognormal(0.0, 1.0, (n, 4)), np.nan)
    w2, h2 = box[:, 2] ** 2, box[:, 3] ** 2
    sigma2 = np.where(
        detected, (var[:, 0] / w2 + var[:, 1] / h2 + var[:, 2] / w2 + var[:, 3] / h2) / 4, np.inf
    )
    flags = rng.random((n_seq, len(ATTRIBUTES))) < 0.3
    tiers = np.where(flags[:, 0], rng.choice(TC_TIERS, n_seq), None)
    per_frame = np.repeat(np.arange(n_seq), n_frames)
    table = {
        "sequence": names[per_frame],
        "frame": np.tile(np.arange(n_frames), n_seq),
        "gt_exist": present,
        **{f"gt_{k}": gt[:, i] for i, k in enumerate("xywh")},
        "detected": detected,
        **{f"box_{k}": box[:, i] for i, k in enumerate("xywh")},
        "objectness": objectness,
        "confidence": objectness * belief[:, 0],
        "evidence_uav": evidence[:, 0],
        "evidence_bg": evidence[:, 1],
        "b_uav": belief[:, 0],
        "b_bg": belief[:, 1],
        "u": 2 / strength,
        "sigma2": sigma2,
        **{f"var_{k}": var[:, i] for i, k in enumerate("xywh")},
        "frame_w": np.full(n, width),
        "frame_h": np.full(n, height),
        **{flag: flags[per_frame, i] for i, flag in enumerate(ATTRIBUTES)},
        "TC_tier": tiers[per_frame],
    }
    return validate_records(pd.DataFrame(table), f"synthetic {modality} records")


def make_split(n_seq: int, n_frames: int, seed: int) -> PairedFrames:
    rng = np.random.default_rng(seed)
    return pair_records({m: make_records(m, n_seq, n_frames, rng) for m in ("infrared", "visible")})


def median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def frame_by_frame_diff(paired: PairedFrames, method: str, lam: float) -> float:
    """max |records-level − per-frame fuse()| over belief and uncertainty on the first CHECK_FRAMES frames."""
    out = apply_method(Method(method, lam), paired)
    opinions = stream_opinions(paired, "vacuous")
    views = [opinions[m] for m in out.modalities]
    worst = 0.0
    for i in range(min(CHECK_FRAMES, paired.num_frames)):
        one = [Opinion(v.belief[i : i + 1], v.uncertainty[i : i + 1]) for v in views]
        ref = fuse(method, one, lam=lam)
        worst = max(
            worst,
            float(np.abs(out.belief[i] - ref.belief[0].numpy()).max()),
            float(abs(out.uncertainty[i] - ref.uncertainty[0].item())),
        )
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=100)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    start = time.perf_counter()
    splits = {
        "val": make_split(args.sequences, args.frames, 1),
        "test": make_split(args.sequences, args.frames, 2),
    }
    print(
        f"records: {splits['val'].num_frames:,} val + {splits['test'].num_frames:,} test paired frames "
        f"({time.perf_counter() - start:.1f} s to build); torch threads: {torch.get_num_threads()}"
    )
    torch.manual_seed(0)
    gate = GateMLP().eval()

    rows = {}
    for method in METHODS:
        row = {
            f"apply λ={lam:g}": median_seconds(
                lambda method=method, lam=lam: apply_method(Method(method, lam), splits["val"], gate=gate),
                args.repeats,
            )
            for lam in LAMBDAS
        }
        row["evaluate val+test"] = median_seconds(
            lambda method=method: evaluate_method(splits, Method(method), theta="auto", gate=gate),
            args.repeats,
        )
        rows[method] = row
        print(f"  {method}: done", flush=True)
    table = pd.DataFrame.from_dict(rows, orient="index")
    shape = f"{args.sequences} sequences × {args.frames} frames per split"
    with pd.option_context(*DISPLAY, "display.float_format", "{:.4f}".format):
        print(f"\nseconds, median of {args.repeats} ({shape})")
        print(table)

    print(f"\nrecords-level fusion vs fuse() frame by frame, first {CHECK_FRAMES} val frames: max |diff|")
    checks = pd.DataFrame(
        {
            f"λ={lam:g}": [frame_by_frame_diff(splits["val"], m, lam) for m in BELIEF_FUSION]
            for lam in LAMBDAS
        },
        index=list(BELIEF_FUSION),
    )
    with pd.option_context(*DISPLAY, "display.float_format", "{:.2e}".format):
        print(checks)


if __name__ == "__main__":
    main()
