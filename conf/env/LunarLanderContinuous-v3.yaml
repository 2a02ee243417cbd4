# @package _global_
# Rewards per step are mostly within [-1, 1] plus -100 / +100 at the end: the paper's rho = 4.
env:
  name: LunarLanderContinuous-v3
  constructor: torchrl.envs.GymEnv
  kwargs: {}
  max_episode_steps: null
critics: 8
collector:
  total_frames: 200_000
replay_buffer:
  batch_size: 256
loss:
  rho: 4.0
