# @package _global_
# rl-baselines3-zoo hyperparams/sac.yml, Swimmer-v4 (here on v5's dynamics): gamma 0.999, 10k
# learning starts, Stable-Baselines3's other defaults (conf/algo/sac_zoo.yaml).
collector: {init_random_frames: 10_000}
sac: {tuned_for: Swimmer-v5, gamma: 0.999}
