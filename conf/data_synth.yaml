# uavfuse data synth — write the synthetic Anti-UAV RGB-T dataset (schema: uavfuse.data.synth.config).
#   uavfuse data synth                               # the CPU demo preset into data/synth/default
#   uavfuse data synth synth=tiny out=/tmp/tiny seed=3
#   uavfuse data synth synth=paper num_workers=16 synth.splits.train=20
# Re-running with the same config is a no-op; a different config at the same out= needs overwrite=true.
defaults:
  - data_synth_schema
  - synth: default
  - _self_

out: data/synth/${synth.name}
seed: 0
overwrite: false
num_workers: 2

synth:
  seed: ${seed}

hydra:
  job:
    name: data_synth
    chdir: false
  run:
    dir: outputs/data_synth/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/data_synth/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
