# @package _global_
# CBDPI against the paper's SAC on MountainCarContinuous-v0, 3 seeds
defaults:
  - override /env: MountainCarContinuous-v0
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
hydra:
  sweep:
    dir: multirun/mountaincar
    subdir: ${env.name}/${algo}/${seed}
  sweeper:
    params:
      algo: cbdpi,sac
      seed: 0,1,2
