# @package _global_
# rl-baselines3-zoo hyperparams/crossq.yml, BipedalWalker-v3: buffer 300k, gamma 0.98, 10k learning
# starts, actor [256, 256], critic [1024, 1024]. The critic is halved here to [512, 512]: on a
# 2-core CPU one gradient step of the 1024-wide critics took 3x as long (docs/baselines.md);
# crossq.critic_hidden=[1024,1024] restores the zoo's. One gradient step per env step, taken
# 50 at a time every 50 env steps.
replay_buffer: {capacity: 300_000, batch_size: 256}
collector: {frames_per_batch: 50, init_random_frames: 10_000}
schedule: {updates_per_batch: 50}
crossq: {tuned_for: BipedalWalker-v3, gamma: 0.98, critic_hidden: [512, 512]}