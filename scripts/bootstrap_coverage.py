"""Coverage of the two-way bootstrap interval (uavfuse.evaluation.statistics) on a simulated design.

Design (no effect): the per-cell difference a − b of seed i and sequence j is s_i + q_j + e_ij with a seed
component s_i ~ N(0, σ_seed²), a sequence component q_j ~ N(0, σ_seq²) and noise e_ij ~ N(0, σ_cell²); the
true mean difference is 0, so an interval covers when it contains 0. Prints the coverage (and its binomial
standard error) of the 1 − α interval over ``--repetitions`` data sets drawn from a fixed generator.

    python scripts/bootstrap_coverage.py                      # 30 sequences x 3 seeds, 1000 repetitions
    python scripts/bootstrap_coverage.py --seeds 10 --sigma-seed 0
"""

from __future__ import annotations

import argparse

import numpy as np

from uavfuse.evaluation.statistics import Resampler, StatsConfig, estimate, sequence_mean


def coverage(args: argparse.Namespace) -> tuple[float, float]:
    rng = np.random.default_rng(args.data_seed)
    resampler = Resampler(StatsConfig(replicates=args.replicates))
    seeds = tuple(range(args.seeds))
    zeros = sequence_mean(seeds, np.zeros((args.seeds, args.sequences)))
    covered = 0
    for _ in range(args.repetitions):
        diff = (
            rng.normal(0, args.sigma_seed, (args.seeds, 1))
            + rng.normal(0, args.sigma_seq, (1, args.sequences))
            + rng.normal(0, args.sigma_cell, (args.seeds, args.sequences))
        )
        est = estimate([(1.0, sequence_mean(seeds, diff)), (-1.0, zeros)], resampler)
        covered += est.ci_lo <= 0.0 <= est.ci_hi
    rate = covered / args.repetitions
    return rate, float(np.sqrt(rate * (1 - rate) / args.repetitions))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sequences", type=int, default=30)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--sigma-seed", type=float, default=0.01)
    parser.add_argument("--sigma-seq", type=float, default=0.02)
    parser.add_argument("--sigma-cell", type=float, default=0.01)
    parser.add_argument("--repetitions", type=int, default=1000)
    parser.add_argument("--replicates", type=int, default=2000)
    parser.add_argument("--data-seed", type=int, default=0)
    args = parser.parse_args()
    rate, se = coverage(args)
    print(
        f"{args.sequences} sequences x {args.seeds} seeds, σ seed/sequence/cell = {args.sigma_seed:g}/"
        f"{args.sigma_seq:g}/{args.sigma_cell:g}, {args.repetitions} repetitions, B = {args.replicates}: "
        f"coverage of the 95 % interval {rate:.3f} ± {se:.3f}"
    )


if __name__ == "__main__":
    main()
