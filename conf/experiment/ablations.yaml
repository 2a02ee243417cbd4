# @package _global_
# 4.3's ablations of CBDPI on Pendulum-v1, one change each (conf/ablation/), 3 seeds
defaults:
  - override /env: Pendulum-v1
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
hydra:
  sweep:
    dir: multirun/ablations
    subdir: ${env.name}/cbdpi_${hydra:runtime.choices.ablation}/${seed}
  sweeper:
    params:
      +ablation: no_dueling,no_stabilize,vae_actor
      seed: 0,1,2
