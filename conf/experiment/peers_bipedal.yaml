# @package _global_
# The strongest peers with rl-baselines3-zoo's tuned BipedalWalker-v3 settings (conf/algo_env/),
# 3 seeds to 100k env steps, evaluated every 5k (10 episodes); 40-95 min per run on one core
# (docs/baselines.md). Add algo=cbdpi with experiment=bipedal_cpu for CBDPI.
defaults:
  - override /env: BipedalWalker-v3
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
collector: {total_frames: 100_000}
eval: {interval: 5000}
checkpoint: {interval: 10_000}
hydra:
  sweep:
    dir: multirun/peers_bipedal
    subdir: ${env.name}/${algo}/${seed}
  sweeper:
    params:
      algo: tqc,sac_zoo,td3,crossq
      seed: 0,1,2
