# The study (`uavfuse run`): train both streams per seed, record, fuse, evaluate, report.
# Every key and its default is declared once in the schema (uavfuse.config.StudyConfig, registered as
# study_schema); this file only selects the group options of the study's settings (DESIGN.md §3), and
# experiments/<name>.yaml state only their deltas (`experiment=<name>`, default: the CPU demo).
defaults:
  - study_schema
  - model: yolov5s
  - train: paper
  - trainer: cpu
  - synth@dataset.synth: default
  - synth@detect_track.reappearance: reappearance
  - degrade: null
  - _self_
  - experiment: default
  - debug: null

hydra:
  callbacks:
    study:                  # MLflow database, experiment and parent run before a multirun; report after
      _target_: uavfuse.workflow.sweep.StudySweepCallback
  run:
    dir: ${paths.root}/outputs/${study}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${paths.root}/multirun/${study}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}
