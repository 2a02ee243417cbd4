# @package _global_
# MuJoCo (pip install -e ".[mujoco]"): +1 a step alive, a fall terminates. No CBDPI setting here: what the rule for a
# new env derives comes from it (docs/rule.md), the rest from conf/config.yaml; the file names the env, so that the
# peers' tuned settings (conf/algo_env/) apply.
env:
  name: Hopper-v5
  constructor: torchrl.envs.GymEnv
  kwargs: {}
  max_episode_steps: null
