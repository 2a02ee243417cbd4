# @package _global_
# MuJoCo (pip install -e ".[mujoco]"): forward speed a step, 1000-step episodes, no termination. No CBDPI setting here:
# what the rule for a new env derives comes from it (docs/rule.md), the rest from conf/config.yaml; the file names the
# env, so that the peers' tuned settings (conf/algo_env/) apply.
env:
  name: Swimmer-v5
  constructor: torchrl.envs.GymEnv
  kwargs: {}
  max_episode_steps: null
