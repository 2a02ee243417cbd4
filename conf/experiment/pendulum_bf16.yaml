# @package _global_
# CBDPI's critic fits in bf16 (precision) on Pendulum-v1, 3 seeds, against experiment=pendulum's fp32
defaults:
  - override /env: Pendulum-v1
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
hydra:
  sweep:
    dir: multirun/pendulum_bf16
    subdir: ${env.name}/cbdpi_precision_bf16/${seed}
  sweeper:
    params:
      precision: bf16
      seed: 0,1,2
