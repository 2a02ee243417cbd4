# @package _global_
# Exploration test: -0.1 * a^2 per step, +100 at the goal. rho = 4 follows the paper.
env:
  name: MountainCarContinuous-v0
  constructor: torchrl.envs.GymEnv
  kwargs: {}
  max_episode_steps: null
critics: 4
collector:
  total_frames: 20_000
replay_buffer:
  batch_size: 256
loss:
  rho: 4.0
eval:
  interval: 2000
checkpoint:
  interval: 0
