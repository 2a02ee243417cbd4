# @package _global_
# rl-baselines3-zoo hyperparams/sac.yml, Hopper-v4 (the MuJoCo defaults, here on v5's dynamics):
# 10k learning starts, Stable-Baselines3's other defaults (conf/algo/sac_zoo.yaml).
collector: {init_random_frames: 10_000}
sac: {tuned_for: Hopper-v5}
