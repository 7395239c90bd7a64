# Snellius (SURF) via hydra-submitit-launcher: one A100 per job, 18 CPUs per GPU (an H100 node gives 16:
# use hydra/launcher=snellius_h100). Select with `hydra/launcher=snellius`; the account goes in
# `hydra.launcher.account=<project>` (or SBATCH_ACCOUNT in the environment; additional_parameters is an
# empty mapping, so adding a key to it takes a `+`: `+hydra.launcher.additional_parameters.account=...`).
# This release of the launcher has no `srun_args` / `python` keys; the environment comes from `setup`.
# The submitting process waits for the whole array; failed tasks can still show as COMPLETED in sacct:
# failures are in <sweep dir>/.submitit/<job>/*.err and as missing/FAILED runs in the report.
defaults:
  - submitit_slurm

partition: gpu_a100
gpus_per_node: 1
tasks_per_node: 1
nodes: 1
cpus_per_task: 18
mem_gb: 120
timeout_min: 720
array_parallelism: 24
max_num_timeout: 2
setup:
  - module purge
  - module load 2023
  - module load Python/3.11.3-GCCcore-12.3.0
  - source ${oc.env:UAVFUSE_VENV,${paths.root}/.venv}/bin/activate
  - export OMP_NUM_THREADS=1
additional_parameters: {}
