# @package _global_
# rl-baselines3-zoo hyperparams/sac.yml, BipedalWalker-v3: lr 7.3e-4, buffer 300k, batch 256,
# gamma 0.98, tau 0.02, 64 gradient steps every 64 env steps, 10k learning starts, [400, 300];
# gSDE (use_sde, log_std_init -3) is not used here. 50 steps every 50 env steps instead of 64:
# the same one gradient step per env step, with evaluations on the 5k grid.
replay_buffer: {capacity: 300_000, batch_size: 256}
collector: {frames_per_batch: 50, init_random_frames: 10_000}
schedule: {updates_per_batch: 50}
sac: {tuned_for: BipedalWalker-v3, hidden: [400, 300], lr: 7.3e-4, gamma: 0.98, tau: 0.02}