# @package _global_
# DeepMind Control Suite (TorchRL's DMControlEnv, needs `pip install -e .[dmc]`): proof that
# non-Gym TorchRL envs compose. Observations are a dict of entries, joined into "observation".
# Rewards are in [0, 1] per step over 1000-step episodes; actions in [-1, 1]^6.
env:
  name: cheetah
  constructor: torchrl.envs.DMControlEnv
  kwargs:
    task_name: run
  observation_keys: [position, velocity]
eval:
  interval: 10_000
  episodes: 2
