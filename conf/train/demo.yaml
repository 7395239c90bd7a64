# CPU demo recipe (DESIGN.md §8), deltas on `paper`; pair with model=tiny and 128-px training crops
# (data.train_crop: 128) on full-frame validation. Short schedules: warm-up in steps (100), LR decay
# tied to each stage's step budget, EMA tau a fraction of the budget, batch 16 without accumulation,
# bf16 autocast on the CPU. Budgets are optimizer steps (~9 steps/s on a 2-core CPU for YOLOv5n at 128 px).
defaults:
  - paper
  - _self_

precision: bf16-mixed

baseline:
  epochs: null
  max_steps: 2000
  batch_size: 16
  accumulate: 1
  optim:
    warmup_epochs: 0.0
    warmup_min_steps: 100
  ema_tau: 500.0
  val_every_steps: 500

gaussian:
  head_epochs: null
  head_max_steps: 100
  epochs: null
  max_steps: 400
  batch_size: 16
  ema_tau: 100.0
  val_every_steps: 250

evidential:
  epochs: null
  max_steps: 400
  batch_size: 16
  kl_anneal_epochs: 2         # epoch = step / steps_per_epoch (fractional)
  ema_tau: 100.0
  val_every_steps: 200

gate:
  epochs: 20
