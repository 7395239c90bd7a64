# The study's training protocol (DESIGN.md §3; schema: uavfuse.study.training.TrainConfig).
# Budgets: `epochs`, or `max_steps` optimizer steps when set. Schedules are functions of the optimizer step.
precision: 32-true            # 32-true | bf16-mixed | 16-mixed (Lightning)

baseline:                     # standard YOLOv5s training
  epochs: 20
  max_steps: null
  batch_size: 16
  accumulate: 4               # nominal batch 64, as YOLOv5 (nbs = 64)
  grad_clip: 10.0
  optim:
    optimizer: sgd            # Nesterov
    lr0: 0.01
    lrf: 0.01                 # final lr = lr0 * lrf
    momentum: 0.937
    weight_decay: 0.0005      # conv / linear weights only (no decay on norm weights or biases)
    decay: linear             # linear | cosine | constant, over the stage's step budget
    warmup_epochs: 3.0
    warmup_min_steps: 100     # warm-up = max(round(warmup_epochs * steps_per_epoch), warmup_min_steps)
    warmup_bias_lr: 0.1
    warmup_momentum: 0.8
  ema_decay: 0.9999
  ema_tau: 2000.0
  loss: {box: 0.05, obj: 1.0, cls: 0.5, var: 0.1, evi: 1.0, edl_form: log, neg_ratio: 3, hard_fraction: 0.5, ignore_iou: 0.5, anchor_t: 4.0}
  val_every_steps: null       # null = validate (val/ap50) after every epoch

gaussian:                     # Stage 1: variance heads on the frozen baseline, then full fine-tune
  head_epochs: 5.0            # head warm-up: only `var` trains, constant head_lr
  head_max_steps: null
  head_lr: 0.001
  epochs: 25                  # full fine-tune
  max_steps: null
  batch_size: 64
  accumulate: 1
  grad_clip: 10.0
  optim:
    optimizer: adamw
    lr0: 0.0001
    lrf: 0.01                 # cosine to 1 %
    momentum: 0.9             # AdamW beta1
    weight_decay: 0.0001
    decay: cosine
    warmup_epochs: 0.0
    warmup_min_steps: 0
    warmup_bias_lr: null
    warmup_momentum: null
  ema_decay: 0.9999
  ema_tau: 2000.0
  loss: {box: 0.05, obj: 1.0, cls: 0.5, var: 0.1, evi: 1.0, edl_form: log, neg_ratio: 3, hard_fraction: 0.5, ignore_iou: 0.5, anchor_t: 4.0}
  val_every_steps: null

evidential:                   # Stage 2: only the evidence head, KL annealed over kl_anneal_epochs
  epochs: 20
  max_steps: null
  batch_size: 64
  accumulate: 1
  grad_clip: 10.0
  kl_anneal_epochs: 10
  optim:
    optimizer: adamw
    lr0: 0.001
    lrf: 0.01
    momentum: 0.9
    weight_decay: 0.0001
    decay: cosine
    warmup_epochs: 0.0
    warmup_min_steps: 0
    warmup_bias_lr: null
    warmup_momentum: null
  ema_decay: 0.9999
  ema_tau: 2000.0
  loss: {box: 0.05, obj: 1.0, cls: 0.5, var: 0.1, evi: 1.0, edl_form: log, neg_ratio: 3, hard_fraction: 0.5, ignore_iou: 0.5, anchor_t: 4.0}
  val_every_steps: null

gate:                         # GateMLP on both streams' train-split beliefs (BCE of P_fused(uav) vs presence)
  epochs: 20
  lr: 0.01                    # Adam, constant
  batch_size: 256
  hidden: 16
