# Seconds-long schedules for CI / tests, deltas on `paper` (pair with a tiny model, e.g. model=tiny with
# width_multiple 0.125, and small frames). Exercises every code path: warm-up, both Gaussian phases,
# KL annealing, EMA, bf16 autocast.
defaults:
  - paper
  - _self_

precision: bf16-mixed

baseline:
  epochs: null
  max_steps: 8
  batch_size: 8
  accumulate: 1
  optim:
    warmup_epochs: 0.0
    warmup_min_steps: 3
  ema_tau: 2.0

gaussian:
  head_epochs: null
  head_max_steps: 2
  epochs: null
  max_steps: 4
  batch_size: 8
  ema_tau: 2.0

evidential:
  epochs: null
  max_steps: 4
  batch_size: 8
  kl_anneal_epochs: 1
  ema_tau: 2.0

gate:
  epochs: 3
  batch_size: 16
