# @package _global_
# The paper's comparison (4.2): CBDPI with every default (16 critics) against the paper's SAC on
# BipedalWalker-v3, 3 seeds to 50k frames (16 critics: 0.4-0.85 s per env step on a 2-core CPU,
# ~6-12 h per seed; a checkpoint every 2500 frames). collector.total_frames=100000 extends them.
defaults:
  - override /env: BipedalWalker-v3
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
collector: {total_frames: 50_000}
eval: {interval: 5000}
checkpoint: {interval: 2500}
hydra:
  sweep:
    dir: multirun/bipedal
    subdir: ${env.name}/${algo}/${seed}
  sweeper:
    params:
      algo: cbdpi,sac
      seed: 0,1,2
