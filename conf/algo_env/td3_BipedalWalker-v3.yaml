# @package _global_
# rl-baselines3-zoo hyperparams/td3.yml, BipedalWalker-v3: lr 1e-3, gamma 0.98, buffer 200k,
# 10k learning starts, Gaussian action noise 0.1, [400, 300], and as many gradient steps as env
# steps at the end of each episode. Here: 50 gradient steps every 50 env steps (the same one
# per env step, evaluations on the 5k grid).
replay_buffer: {capacity: 200_000, batch_size: 256}
collector: {frames_per_batch: 50, init_random_frames: 10_000}
schedule: {updates_per_batch: 50}
td3: {tuned_for: BipedalWalker-v3, gamma: 0.98, exploration_noise: 0.1}