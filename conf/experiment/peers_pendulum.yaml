# @package _global_
# Every algorithm on Pendulum-v1 to 20k env steps (rl-baselines3-zoo's budget), 5 seeds; the
# peers take 8-14 min per run on one core, CBDPI (the env file's 4 critics) ~40.
defaults:
  - override /env: Pendulum-v1
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
collector: {total_frames: 20_000}
hydra:
  sweep:
    dir: multirun/peers_pendulum
    subdir: ${env.name}/${algo}/${seed}
  sweeper:
    params:
      algo: cbdpi,sac,sac_zoo,tqc,td3,crossq
      seed: 0,1,2,3,4
