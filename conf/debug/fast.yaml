# @package _global_
# `debug=fast`: the whole chain in about a minute on any experiment — one seed, a few optimizer steps per
# stage, one λ and encoding, no bench — into its own MLflow experiment and report (study=debug).
study: debug
seeds: [0]
stream_workers: 1
train:
  baseline:
    epochs: null
    max_steps: 4
    validate: false
    optim: {warmup_epochs: 0.0, warmup_min_steps: 1}   # the warm-up must fit the 4-step budget
  gaussian: {head_epochs: null, head_max_steps: 2, epochs: null, max_steps: 2, validate: false}
  evidential: {epochs: null, max_steps: 2, validate: false}
  gate: {epochs: 1}
eval:
  lambdas: [1.0]
  encodings: [vacuous]
bench:
  enabled: false
