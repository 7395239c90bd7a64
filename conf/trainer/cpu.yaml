# Hardware and bookkeeping (schema: uavfuse.study.training.TrainerConfig); never part of an artifact key.
accelerator: cpu
devices: 1
progress_bar: true
log_every_n_steps: 10
checkpoint_every_n_steps: 200   # last.ckpt cadence (optimizer steps): what a killed stage resumes from
infer_batch_size: 32
