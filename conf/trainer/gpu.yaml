# One GPU (deltas on uavfuse.config.TrainerConfig); never part of an artifact key.
accelerator: gpu
log_every_n_steps: 50
checkpoint_every_n_steps: 500
infer_batch_size: 64
