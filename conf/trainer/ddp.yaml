# Multi-GPU training of one stage with Lightning DDP on one node (uavfuse.config.TrainerConfig).
# Use with a Slurm launcher that grants the GPUs, e.g. hydra.launcher.gpus_per_node=4 and
# hydra.launcher.tasks_per_node=4 (one process per GPU, as Lightning's SLURM environment expects).
defaults:
  - gpu
  - _self_

devices: 4
# Explicit, so trainer.devices=1 runs the same DDP path (make gpu-check). The Gaussian stage's trainer
# adds unused-parameter detection (uavfuse.workflow.training.stage_strategy).
strategy: ddp
