# @package _global_
# rl-baselines3-zoo hyperparams/tqc.yml, Swimmer-v4 (here on v5's dynamics): gamma 0.999, 10k
# learning starts, sb3-contrib's other defaults (conf/algo/tqc.yaml).
collector: {init_random_frames: 10_000}
tqc: {tuned_for: Swimmer-v5, gamma: 0.999}
