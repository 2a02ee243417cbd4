# @package _global_
# rl-baselines3-zoo hyperparams/tqc.yml, BipedalWalker-v3 (the same values as its SAC): lr 7.3e-4,
# buffer 300k, batch 256, gamma 0.98, tau 0.02, 64 gradient steps every 64 env steps, 10k
# learning starts, [400, 300], sb3-contrib's 2 critics x 25 quantiles, 2 dropped per critic;
# gSDE is not used here. 50/50 instead of 64/64: see sac_zoo_BipedalWalker-v3.yaml.
replay_buffer: {capacity: 300_000, batch_size: 256}
collector: {frames_per_batch: 50, init_random_frames: 10_000}
schedule: {updates_per_batch: 50}
tqc: {tuned_for: BipedalWalker-v3, hidden: [400, 300], lr: 7.3e-4, gamma: 0.98, tau: 0.02}