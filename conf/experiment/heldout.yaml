# @package _global_
# The check of the rule for a new env on envs no study tuned on: CBDPI with the rule's settings
# (cbdpi/rule.py at the commit the rule was fixed at, docs/rule.md) against TQC and SAC with
# rl-baselines3-zoo's settings for these envs (conf/algo_env/), 5 seeds to 50k env steps, 10
# evaluation episodes every 5k. From a checkout pinned at the rule's commit:
#   python train.py -m +experiment=heldout hydra/launcher=parallel hydra.launcher.n_jobs=2
# The peers need no rule: hydra.sweeper.params.algo=tqc,sac_zoo runs them alone.
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
collector: {total_frames: 50_000}
eval: {interval: 5000, episodes: 10}
checkpoint: {interval: 5000}
hydra:
  sweep:
    dir: multirun/heldout
    subdir: ${env.name}/${algo}/${seed}
  sweeper:
    params:
      env: Hopper-v5,Swimmer-v5
      algo: tqc,sac_zoo,cbdpi
      seed: 0,1,2,3,4
