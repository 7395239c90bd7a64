# One GPU (schema: uavfuse.study.training.TrainerConfig); never part of an artifact key.
accelerator: gpu
devices: 1
progress_bar: true
log_every_n_steps: 50
checkpoint_every_n_steps: 500
infer_batch_size: 64
