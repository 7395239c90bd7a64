# Snellius H100 partition: 16 CPUs per GPU. Otherwise as snellius.yaml.
defaults:
  - snellius

partition: gpu_h100
cpus_per_task: 16
