# Parallel jobs on this machine (hydra-submitit-launcher's local executor): `hydra/launcher=local`.
defaults:
  - submitit_local

timeout_min: 120
cpus_per_task: 1
tasks_per_node: 1
nodes: 1
