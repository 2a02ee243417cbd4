# @package _global_
# What the Pendulum-v1 study's best trial suggests for BipedalWalker-v3 (docs/results.md): a
# larger Eq. 4 alpha and Adam learning rates, 2 critics of batch 128, gamma 0.98; rho keeps the
# paper's 4 (BipedalWalker's reward scale, not Pendulum's). 3 seeds to 50k frames, a checkpoint
# every 5000; compare with +experiment=bipedal_cpu (4 critics, the paper's rates).
defaults:
  - override /env: BipedalWalker-v3
resume: auto
threads: 1
label: cbdpi (Pendulum-tuned)
critics: 2
replay_buffer: {batch_size: 128}
loss: {alpha: 0.729, actor_lambda: 0.309, gamma: 0.98}
optim: {critic_lr: 6.84e-4, actor_lr: 8.80e-4}
collector: {total_frames: 50_000}
eval: {interval: 5000}
checkpoint: {interval: 5000}
hydra:
  sweep:
    dir: multirun/bipedal_tuned
    subdir: ${env.name}/${algo}_tuned/${seed}
  sweeper:
    params:
      seed: 0,1,2
