# @package _global_
# rl-baselines3-zoo hyperparams/td3.yml, Pendulum: Gaussian action noise 0.1, 1000 learning starts
# (Pendulum's env file's warm-up), Stable-Baselines3's other defaults (conf/algo/td3.yaml).
td3: {tuned_for: Pendulum-v1, exploration_noise: 0.1}