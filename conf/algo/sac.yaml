# @package _global_
# Soft Actor-Critic with the paper's settings (4.2), the baseline of its comparison, built from
# TorchRL's SACLoss (cbdpi/baselines/sac.py). Only this file's sections and the run's shared
# sections (env, collector, replay_buffer, eval, checkpoint, logger) apply; CBDPI's are ignored.
algo: sac
replay_buffer: {capacity: 100_000, batch_size: 256}   # the paper's SAC (4.2)
sac:
  hidden: [256, 256]     # actor and each critic: 2 hidden layers of 256 (4.2), ReLU
  lr: 1.0e-4             # Adam, one per actor / critics / entropy coefficient (4.2)
  gamma: 0.99
  tau: 0.005             # SoftUpdate (Polyak) rate of the target critics
  init_alpha: 1.0        # initial entropy coefficient, then tuned towards target_entropy
  target_entropy: auto   # auto: -dim(A); or a number
  num_qvalue_nets: 2     # clipped double-Q
  scale_lb: 0.1          # lower bound of the policy std (TorchRL sota-implementations/sac)
