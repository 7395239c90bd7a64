# The CPU: the schema's defaults (uavfuse.config.TrainerConfig); never part of an artifact key.
# Record inference in batches of 8: on a 2-core AVX2 CPU the tiny demo detector infers 43 frames/s per
# core at batch 8 against 31 at 32 (the activations of a small batch stay in cache).
infer_batch_size: 8
