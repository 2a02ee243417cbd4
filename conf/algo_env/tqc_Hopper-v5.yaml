# @package _global_
# rl-baselines3-zoo hyperparams/tqc.yml, Hopper-v4 (here on v5's dynamics): 10k learning starts,
# 5 top quantiles dropped per critic, sb3-contrib's other defaults (conf/algo/tqc.yaml).
collector: {init_random_frames: 10_000}
tqc: {tuned_for: Hopper-v5, drop_per_net: 5}
