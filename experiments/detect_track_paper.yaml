# @package _global_
# Detect-track as the study's appendix ran it, on the real Anti-UAV RGB-T release, after the paper main job
# (`make sweep EXP=paper data.root=...`): `make run EXP=detect_track_paper ARGS="data.root=/path/to/Anti-UAV-RGBT
# detect_track.checkpoint=/path/to/model_general.pth"`. Per seed and stream SiamCAR itself (ResNet-50, its
# adjust layers, down and CAR head: `detect_track.backbone: resnet50`), started from SiamCAR's released
# general model (VID, YouTube-BB, DET, COCO, GOT-10k, LaSOT) read from a local file; it is never downloaded,
# and without one the tracker trains from scratch. Not part of experiment=paper. Deltas on paper.yaml.
defaults:
  - paper

task: detect_track
detect_track:
  backbone: resnet50
  checkpoint: null          # the SiamCAR model (or ResNet-50) file; key layout: uavfuse/tracker/checkpoint.py
  data: [default]           # the real benchmark (the synthetic reappearance preset is the CPU demo's)
  out: ${paths.reports}/detect_track_paper
  pairs_gap: 100            # SiamCAR's frame range
  pairs_shift: 0.25         # SiamCAR's search shift, 64 of 255 px
  pairs_scale: 0.18         # SiamCAR's search scale jitter
  pairs_workers: 8          # per worker process: the default 2 side by side take 16 cores
  # The appendix's epochs and learning rates. An epoch is 20k pairs: our choice, the appendix does not say
  # (SiamCAR's own is 600k pairs over six datasets).
  siamcar:                  # "standard SiamCAR training" for 20 epochs: batch 80, SGD, lr 0.001 -> 0.005
    epochs: 20              # warm-up over 5 epochs, then log decay to 0.0005; layers 2-4 train from
    pairs_per_epoch: 20000  # epoch 10 at 0.1x the learning rate
    batch_size: 80
    optim: {lr0: 0.005, decay: siamcar, lrf: 0.1}
    train_backbone: true
    backbone_from_epoch: 10
    backbone_lr_scale: 0.1
  gaussian:                 # Stage 1: Gaussian heads, 30 epochs, SGD, lr 1e-4, weight decay 1e-4
    epochs: 30
    pairs_per_epoch: 20000
    batch_size: 80
    optim: {lr0: 1.0e-4, decay: constant}
  evidential:               # Stage 2: evidential head, 40 epochs, lr 1e-4 cosine-annealed, KL over 10
    epochs: 40
    pairs_per_epoch: 20000
    batch_size: 80
    optim: {lr0: 1.0e-4, decay: cosine}
    kl_anneal_fraction: 0.25
  verify:                   # beyond the study: the verification head (Adam, as the demo)
    epochs: 10
    pairs_per_epoch: 20000
    batch_size: 80
    optim: {lr0: 1.0e-3}
    kl_anneal_fraction: 0.25
