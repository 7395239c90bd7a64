# @package _global_
# The full study on the real Anti-UAV RGB-T release: `uavfuse -m experiment=paper data.root=/path/to/Anti-UAV-RGBT`
# (or `make sweep EXP=paper`). YOLOv5s per modality, the study's schedules (conf/train/paper.yaml), RGB
# 640x640 and IR native 640x512, seeds 0-2, every method, λ swept for DBF, θ_cls calibrated on val.
defaults:
  - override /model: yolov5s
  - override /train: paper
  - override /trainer: gpu

study: paper
seeds: [0, 1, 2]
dataset:
  generate: false         # real data only: pass data.root=<Anti-UAV RGB-T root>; a missing one is an error
data:
  num_workers: 16
eval:
  lambdas: [0.25, 0.5, 1.0, 2.0, 4.0]
  encodings: [vacuous, objectness]
bench:
  batch_size: 32

# `make sweep EXP=paper data.root=...`: phase 1 trains one job per seed; phase 2 runs one evaluation job
# per seed x method (each DBF job evaluates every λ above); θ_cls calibrated on val (auto).
hydra:
  sweeper:
    params:
      seeds: "[0],[1],[2]"
      eval.methods: "[ir],[rgb],[naive],[abf],[dbf],[dbf_doc],[gated],[dms]"
