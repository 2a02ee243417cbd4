# @package _global_
# CPU-sized configuration: ~20 minutes for 15k frames on an idle 2-core CPU (docs/performance.md).
# rho: per-step rewards span [-16.3, 0], so rho = 4 saturates the advantage head (docs/algorithm.md, choice 9).
# loss.alpha: the paper's 0.1. With 1.0 CBDPI learned earlier (5k-9k frames) but was level from 10k frames
# on (3 seeds each, docs/results.md).
env:
  name: Pendulum-v1
  constructor: torchrl.envs.GymEnv
  kwargs: {}
  max_episode_steps: null
critics: 4
collector:
  total_frames: 15_000
  init_random_frames: 1000
replay_buffer:
  batch_size: 256
loss:
  rho: 40.0
eval:
  interval: 1000
  episodes: 10
checkpoint:
  interval: 0
