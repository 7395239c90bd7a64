# The study's training protocol (DESIGN.md §3): the schema's defaults (uavfuse.config.TrainConfig).
# Baseline YOLOv5 SGD 20 epochs (batch 16 × 4 accumulated); Gaussian heads 5 warm-up + 25 fine-tune
# epochs (AdamW, batch 64, cosine to 1 %); evidence head 20 epochs (KL annealed over 10); gate 20 epochs.
# Precision auto: bf16-mixed on a GPU that supports it, else 16-mixed (variance / evidence heads and the
# losses stay fp32 under autocast); on a CPU bf16 only where AMX makes it faster, else fp32.
