# @package _global_
# `debug=profile`: one seed's streams with Lightning's simple profiler (a per-hook time table after each
# stage), in their own MLflow experiment (study=profile) so no profiled run enters the study's tables.
study: profile
seeds: [0]
stream_workers: 1
trainer:
  profiler: simple
bench:
  enabled: false
