# @package _global_
# TD3 (Fujimoto et al., 2018) from TorchRL's TD3Loss (cbdpi/baselines/td3.py). This file: the
# defaults of Stable-Baselines3's TD3 and TorchRL's sota-implementations/td3 (which agree);
# conf/algo_env/td3_<env>.yaml: rl-baselines3-zoo's tuned values (hyperparams/td3.yml).
algo: td3
replay_buffer: {capacity: 1_000_000, batch_size: 256}
td3:
  hidden: [400, 300]      # actor and each critic
  lr: 1.0e-3
  gamma: 0.99
  tau: 0.005
  num_qvalue_nets: 2
  exploration_noise: 0.1  # std of the Gaussian added to each action while collecting, in half-widths of the box
  policy_noise: 0.2       # target policy smoothing (half-widths)
  noise_clip: 0.5
  policy_delay: 2         # critic steps per actor (and target) step
