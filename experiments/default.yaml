# @package _global_
# The CPU demo and the main job (`make run`): the synthetic default dataset, the tiny-target recipe of
# DESIGN.md §8 (YOLOv5n widths, P3/P4 heads, k-means anchors, 96-px crops, fp32 channels-last, short
# schedules), three seeds, every method, λ ∈ {0.25, …, 4} for DBF / DBF-doc and both opinion encodings.
# Deltas only; the base is conf/config.yaml (the study's settings).
defaults:
  - override /model: tiny
  - override /train: demo
  - override /trainer: cpu

study: default
seeds: [0, 1, 2]
stream_workers: 2        # two single-threaded streams at a time: ~1.4x the throughput of one on 2 cores
img_size:                 # the synthetic cameras' native sizes, padded to multiples of 32
  infrared: [256, 320]
  visible: [224, 384]
data:
  train_crop: 96           # random crops around / away from the target; validation on full frames
stream_overrides:
  visible:                 # the harder stream (dark and light drones against a structured sky)
    train:
      baseline: {max_steps: 1500, ema_tau: 375.0, optim: {lr0: 0.02}}
eval:                      # evaluation over cached records is cheap: fill the λ and encoding tables too
  lambdas: [0.25, 0.5, 1.0, 2.0, 4.0]
  encodings: [vacuous, objectness]
