# The study's training protocol (DESIGN.md §3): the schema's defaults (uavfuse.config.TrainConfig).
# Baseline YOLOv5 SGD 20 epochs (batch 16 × 4 accumulated); Gaussian heads 5 warm-up + 25 fine-tune
# epochs (AdamW, batch 64, cosine to 1 %); evidence head 20 epochs (KL annealed over 10); gate 20 epochs.
