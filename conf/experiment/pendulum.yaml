# @package _global_
# CBDPI against the paper's SAC on Pendulum-v1 (the env file's CPU-sized CBDPI), 3 seeds each:
#   python train.py -m +experiment=pendulum hydra/launcher=parallel hydra.launcher.n_jobs=2
# The same command after a stop runs only what is missing (resume=auto); docs/running.md.
defaults:
  - override /env: Pendulum-v1
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
hydra:
  sweep:
    dir: multirun/pendulum
    subdir: ${env.name}/${algo}/${seed}
  sweeper:
    params:
      algo: cbdpi,sac
      seed: 0,1,2
