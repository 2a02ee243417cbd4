# @package _global_
# rl-baselines3-zoo hyperparams/tqc.yml, Pendulum: lr 1e-3, 64 gradient steps every 64 env steps,
# [64, 64] (gSDE not used here). 50/50 instead: the same rate, evaluations on the 1k grid.
collector: {frames_per_batch: 50}
schedule: {updates_per_batch: 50}
tqc: {tuned_for: Pendulum-v1, hidden: [64, 64], lr: 1.0e-3}