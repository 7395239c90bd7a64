# The study (`uavfuse run`): train both streams per seed, record, fuse, evaluate, report.
# Base = the study's settings (DESIGN.md §3); experiments/<name>.yaml state only their deltas and are
# selected with `experiment=<name>` (default: the CPU demo). Schema: uavfuse.study.driver.
defaults:
  - data: default
  - model: yolov5s
  - train: paper
  - trainer: cpu
  - logger: mlflow
  - eval: default
  - paths: default
  - synth@dataset.synth: default
  - _self_
  - experiment: default

study: default          # the MLflow experiment and reports/<study>/ folder; each experiment file names itself
seeds: [0, 1, 2]
modalities: [infrared, visible]
stream_workers: 1         # processes training (seed, modality) streams side by side, cores split between them
img_size:                 # network input [H, W] per modality; null = the study's (IR 512x640, RGB 640x640)
  infrared: null
  visible: null

phase: all                # all | train | eval (a sweep's two phases; eval jobs never train)

dataset:
  generate: true          # generate the synthetic set (dataset.synth) when data.root holds no dataset

bench:
  enabled: true
  split: test
  batch_size: 8
  warmup: 3
  repeats: 10

report:
  enabled: true

logger:
  experiment_name: ${study}
  tracking_uri: sqlite:///${paths.root}/mlflow.db

hydra:
  callbacks:
    study:                  # MLflow database, experiment and parent run before a multirun; report after
      _target_: uavfuse.study.sweep.StudySweepCallback
  run:
    dir: ${paths.root}/outputs/${study}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.root}/multirun/${study}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}
