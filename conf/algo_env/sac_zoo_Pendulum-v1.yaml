# @package _global_
# rl-baselines3-zoo hyperparams/sac.yml, Pendulum-v1: lr 1e-3, Stable-Baselines3's other defaults
# (conf/algo/sac_zoo.yaml). Learning starts after Pendulum's env file's 1000 random frames.
sac: {tuned_for: Pendulum-v1, lr: 1.0e-3}