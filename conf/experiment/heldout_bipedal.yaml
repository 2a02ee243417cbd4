# @package _global_
# CBDPI with the rule's settings on BipedalWalker-v3, which no study tuned on: 5 seeds to 100k env
# steps, evaluated every 5k (10 episodes, the same start states each time), against the peers' runs
# of docs/results.md (TQC, SAC with the zoo's settings, CrossQ, TD3: 5 seeds each, the same
# evaluation). The env file gives no CBDPI settings, so conf/config.yaml's (the rule's where it
# gives one) apply. From a checkout pinned at the rule's commit (docs/rule.md):
#   python train.py -m +experiment=heldout_bipedal hydra/launcher=parallel hydra.launcher.n_jobs=2
defaults:
  - override /env: BipedalWalker-v3
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
label: CBDPI (rule)
collector: {total_frames: 100_000}
eval: {interval: 5000, episodes: 10}
checkpoint: {interval: 5000}
hydra:
  sweep:
    dir: multirun/heldout_bipedal
    subdir: ${env.name}/cbdpi_rule/${seed}
  sweeper:
    params:
      seed: 0,1,2,3,4
