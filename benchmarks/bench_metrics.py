"""Time every metric of uavfuse.metrics on 1,000,000 random frames (1000 sequences × 1000 frames).

Run: ``.venv/bin/python benchmarks/bench_metrics.py [--sequences 1000] [--frames 1000]``. Prints the
median of 3 repeats (time.perf_counter) per metric, in seconds. A script, not a test.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from uavfuse import metrics as M


def make_data(n_seq: int, n_frames: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    n = n_seq * n_frames
    exist = rng.random(n) < 0.95
    gt = np.column_stack([rng.uniform(0, 600, (n, 2)), rng.uniform(4, 60, (n, 2))])
    pred = gt + rng.normal(0, 3, (n, 4)) * np.array([1, 1, 0.3, 0.3])
    pred[:, 2:] = np.abs(pred[:, 2:])
    pred[rng.random(n) < 0.1] = np.nan
    gt_nan = np.where(exist[:, None], gt, np.nan)
    probs_uav = rng.beta(5, 1, n)
    return dict(
        pred=pred,
        gt=gt,
        gt_nan=gt_nan,
        exist=exist,
        seq_id=np.repeat(np.arange(n_seq), n_frames),
        score=rng.random(n),
        probs=np.column_stack([probs_uav, 1 - probs_uav]),
        labels=rng.integers(0, 2, n),
        u=rng.random(n),
        err=rng.random(n),
        sigma=np.round(rng.random(n), 3),  # ties
        pred_present=rng.random(n) < 0.9,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=1000)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    d = make_data(args.sequences, args.frames)
    n_seq = args.sequences
    lists = None

    def seq_lists():
        nonlocal lists
        if lists is None:
            p = [[] if np.isnan(r[0]) else r.tolist() for r in d["pred"]]
            g = d["gt"].tolist()
            e = d["exist"].astype(int).tolist()
            f = args.frames
            lists = [
                (p[i * f : (i + 1) * f], g[i * f : (i + 1) * f], e[i * f : (i + 1) * f]) for i in range(n_seq)
            ]
        return lists

    cases = {
        "iou_xywh": lambda: M.iou_xywh(d["pred"], d["gt"]),
        "antiuav_acc_arrays (antiuav)": lambda: M.antiuav_acc_arrays(
            d["pred"], d["gt"], d["exist"], d["seq_id"]
        ),
        "antiuav_acc_arrays (edtc)": lambda: M.antiuav_acc_arrays(
            d["pred"], d["gt"], d["exist"], d["seq_id"], variant="edtc"
        ),
        "antiuav_acc_arrays (sa)": lambda: M.antiuav_acc_arrays(
            d["pred"], d["gt"], d["exist"], d["seq_id"], variant="sa"
        ),
        "antiuav_acc_dataset (lists)": lambda: M.antiuav_acc_dataset(seq_lists()),
        "average_precision (AP@0.5)": lambda: M.average_precision(d["pred"], d["score"], d["gt_nan"]),
        "mean_average_precision": lambda: M.mean_average_precision(d["pred"], d["score"], d["gt_nan"]),
        "mean_iou": lambda: M.mean_iou(d["pred"], d["gt_nan"]),
        "top_label_calibration (ECE)": lambda: M.top_label_calibration(d["probs"], d["labels"]),
        "auroc": lambda: M.auroc(d["u"], d["labels"]),
        "sparsification (AUSE)": lambda: M.sparsification(d["err"], d["sigma"]),
        "presence_scores": lambda: M.presence_scores(d["pred_present"], d["exist"]),
        "spearman_rho": lambda: M.spearman_rho(d["u"], d["err"]),
        "overlap_coefficient": lambda: M.overlap_coefficient(d["u"][: len(d["u"]) // 2], d["err"]),
    }
    seq_lists()  # build the list input outside the timed region
    n = len(d["exist"])
    print(f"uavfuse.metrics on {n:,} frames ({args.sequences} sequences × {args.frames} frames)")
    print(f"{'metric':<32} {'median s':>10}   (of {args.repeats})")
    for name, fn in cases.items():
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        print(f"{name:<32} {statistics.median(times):>10.3f}")


if __name__ == "__main__":
    main()
