# @package _global_
# Seconds-long end-to-end run for CI and tests: the tiny synthetic split, the smallest network, every
# code path (all stages, records, gate, every method, report). Deltas on conf/config.yaml.
defaults:
  - override /model: tiny
  - override /train: smoke
  - override /trainer: cpu
  - override /synth@dataset.synth: tiny
  - override /synth@detect_track.reappearance: tiny

study: smoke
seeds: [0, 1]
stream_workers: 2        # exercises the main job's parallel stream builder
img_size:
  infrared: [64, 96]
  visible: [64, 96]
model:
  width_multiple: 0.125
  anchors: default        # the tiny split has too few distinct box sizes for a 6-anchor k-means
data:
  num_workers: 0
trainer:
  log_every_n_steps: 2    # the 8-step stages still log a training curve
bench:
  batch_size: 2
  warmup: 1
  repeats: 2
detect_track:              # `task=detect_track` on the smoke study: every stage and path, a few steps each
  reappearance:            # the tiny cameras with one long occlusion per sequence
    name: reappearance_tiny
    n_frames: [20, 20]
    presence: {visible: 0.6, infrared: 0.6, shared: 1.0, oc_share: 1.0, ov_share: 0.0}
  siamcar: {max_steps: 4, batch_size: 4}
  gaussian: {max_steps: 2, batch_size: 4}
  evidential: {max_steps: 2, batch_size: 4}
  verify: {max_steps: 2, batch_size: 4}
  workers: 1               # tiny work: spawning workers would cost more than it saves

# `uavfuse -m experiment=smoke` (and `make sweep EXP=smoke`): 2 seeds x 2 methods x 2 λ jobs.
hydra:
  sweeper:
    params:
      seeds: "[0],[1]"
      eval.methods: "[abf],[dbf]"
      eval.lambdas: "[0.5],[1.0]"
