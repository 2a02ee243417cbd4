# @package _global_
# The paper's environment (4.1). All defaults of config.yaml are its hyper-parameters.
env:
  name: BipedalWalker-v3
  constructor: torchrl.envs.GymEnv
  kwargs: {}
  max_episode_steps: null   # null: the env's own time limit (1600 steps)
