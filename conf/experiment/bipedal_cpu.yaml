# @package _global_
# CBDPI sized for a CPU (4 critics, batch 256, every other setting the paper's) on
# BipedalWalker-v3, 3 seeds to 100k frames (~4 h each on one core)
defaults:
  - override /env: BipedalWalker-v3
resume: auto           # each job: start, continue from its checkpoint, or skip a finished run
threads: 1             # jobs share the cores (one thread each)
collector: {total_frames: 100_000}
eval: {interval: 5000}
checkpoint: {interval: 5000}
hydra:
  sweep:
    dir: multirun/bipedal_cpu
    subdir: ${env.name}/cbdpi_critics_4_batch_256/${seed}
  sweeper:
    params:
      critics: "4"
      replay_buffer.batch_size: "256"
      seed: 0,1,2
