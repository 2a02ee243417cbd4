# @package _global_
# MuJoCo (pip install -e ".[mujoco]"): +1 per step while the pole stands, the episode terminates
# when it falls (a failure) and is truncated at 1000 steps; actions in [-3, 3].
env:
  name: InvertedPendulum-v5
  constructor: torchrl.envs.GymEnv
  kwargs: {}
  max_episode_steps: null
critics: 4
collector:
  total_frames: 20_000
replay_buffer:
  batch_size: 256
eval:
  interval: 1000
  episodes: 10
checkpoint:
  interval: 5000
