# @package _global_
# The detect-track study (`make run EXP=detect_track`, after `make run`): the CPU demo's trained detectors,
# never retrained; per seed and stream a SiamCAR-style tracker on the detector's P3 backbone (SiamCAR,
# Gaussian, evidential and verification stages); detect / detect-track (peak) / detect-track (verification
# head) for IR, RGB and DBF on the default data and on the `reappearance` preset (long occlusions).
# Report: reports/detect_track/ (tables, figures, findings.md). Deltas on experiments/default.yaml.
defaults:
  - default

task: detect_track
