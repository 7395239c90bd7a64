# CPU demo recipe (DESIGN.md §8), deltas on `paper`; pair with model=tiny and 96-px training crops
# (data.train_crop: 96). Short schedules: warm-up in steps (100), LR decay tied to each stage's step
# budget, EMA tau a quarter of the budget, batch 16 without accumulation, no stage validation (the
# study's records evaluate every stream on val and test). Budgets are optimizer steps (the visible
# stream's larger one is in experiment default's stream_overrides), sized so the main job (3 seeds x 2
# streams, two single-threaded streams at a time) fits 30 minutes on a 2-core CPU: 2-7 steps/s per
# stream for YOLOv5n-P34 on 96-px crops, fp32 channels-last, depending on the CPU. Precision `auto` (the
# schema's and paper's):
# bf16 autocast where the CPU has AMX (amx_bf16) and a short measurement finds it faster (~3x there),
# else fp32 (an AVX2 CPU emulates bf16: 1.4x slower than fp32); the choice enters the artifact key.
defaults:
  - paper
  - _self_

baseline:
  epochs: null
  max_steps: 1000             # the thermal stream's; the visible one gets more (experiment default)
  accumulate: 1
  optim:
    warmup_epochs: 0.0          # warm-up = warmup_min_steps (100) optimizer steps
  ema_tau: 250.0              # budget / 4: with tau << budget the ramped decay reaches 0.9999 and the
  validate: false             # average stops following the model ~8 tau steps in

gaussian:
  head_epochs: null
  head_max_steps: 40          # only the variance head trains: a forward and a head-only backward
  epochs: null
  max_steps: 80
  batch_size: 16
  ema_tau: 30.0
  validate: false

evidential:
  epochs: null
  max_steps: 300              # only the evidence head trains (~4x cheaper per step than the baseline)
  batch_size: 16
  optim:
    lr0: 0.02                 # the log-form EDL gradient fades as evidence grows: a 1e-3 head stays at
                              # b_uav ~0.55 on true positives, this one reaches ~0.8 (confidence = obj x b_uav)
  kl_anneal_epochs: 2         # epoch = step / steps_per_epoch (fractional); ~100 steps per epoch here
  ema_tau: 75.0
  validate: false

gate:
  record_stride: 4            # the gate learns from every 4th train frame (train-split inference is 4x cheaper)
