# @package _global_
# The robustness study (`make run EXP=robustness`, after `make run`): the CPU demo's trained detectors,
# never retrained, under every corruption of conf/degrade/all.yaml at severities 1-4 on the test split
# (every 12th frame: 174 corrupted streams' inference fits the 10-minute budget on a 2-core AVX2 CPU),
# every method x both encodings x λ ∈ {0.25, 1, 4}, θ_cls calibrated on clean val.
# Report: reports/robustness/ (tables, figures, findings.md). Deltas on experiments/default.yaml.
defaults:
  - default
  - override /degrade: all

task: robustness
