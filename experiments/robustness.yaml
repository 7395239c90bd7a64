# @package _global_
# The robustness study (`make run EXP=robustness`, after `make run`): the CPU demo's trained detectors,
# never retrained, under every corruption of conf/degrade/all.yaml at severities 1-4 on the test split
# (every 5th frame: 509 paired frames per condition and seed) and on val (every 12th frame, for the second
# θ_cls arm: calibrated under the same condition), every method x both encodings x λ ∈ {0.25, 1, 4}, θ_cls
# calibrated on clean val. 342 corrupted streams: the 216 per-frame ones in 12 passes (seed x modality x
# split, each frame decoded once), the temporal ones read off the clean records. 8 min 42 s on a
# 2-core AVX-512 EPYC (median of two; records 7.5 min, evaluation 1 min); longer without AVX-512 (there, pinned to AVX2, the
# detector infers a third as many frames per second).
# Report: reports/robustness/ (tables, figures, findings.md). Deltas on experiments/default.yaml.
defaults:
  - default
  - override /degrade: all

task: robustness
