# @package _global_
# Soft Actor-Critic, the baseline of the paper's comparison (4.2), built from TorchRL's SACLoss
# (cbdpi/sac.py). Only the sac section and the buffer apply; the CBDPI sections are ignored.
algo: sac
replay_buffer: {capacity: 100_000, batch_size: 256}   # the paper's SAC (4.2)
sac:
  hidden: [256, 256]     # actor and each critic: 2 hidden layers of 256 (4.2), ReLU
  lr: 1.0e-4             # Adam, one per actor / critics / entropy coefficient
  gamma: 0.99
  tau: 0.005             # SoftUpdate (Polyak) rate of the target critics
  init_alpha: 1.0        # initial entropy coefficient, then tuned towards target_entropy
  target_entropy: auto   # auto: -dim(A); or a number
  num_qvalue_nets: 2     # clipped double-Q
  scale_lb: 0.1          # lower bound of the policy std (TorchRL sota-implementations/sac)
