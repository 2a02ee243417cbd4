# @package _global_
# Eq. 4's critic learning rate alpha = 1 (the target r + gamma V(s')) on Pendulum-v1, 3 seeds
defaults:
  - override /env: Pendulum-v1
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
hydra:
  sweep:
    dir: multirun/pendulum_alpha
    subdir: ${env.name}/cbdpi_loss.alpha_1.0/${seed}
  sweeper:
    params:
      loss.alpha: "1.0"
      seed: 0,1,2
