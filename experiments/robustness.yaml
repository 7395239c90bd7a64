# @package _global_
# The robustness study (`make run EXP=robustness`, after `make run`): the CPU demo's trained detectors,
# never retrained, under every corruption of conf/degrade/all.yaml at severities 1-4 on the test split
# (every 12th frame) and on val (every 4th frame, for the second θ_cls arm: calibrated under the same
# condition), every method x both encodings x λ ∈ {0.25, 1, 4}, θ_cls calibrated on clean val. 342 corrupted
# streams: 8 min 49 s on a 2-core AVX-512 EPYC; about twice that on a 2-core AVX2-only one.
# Report: reports/robustness/ (tables, figures, findings.md). Deltas on experiments/default.yaml.
defaults:
  - default
  - override /degrade: all

task: robustness
