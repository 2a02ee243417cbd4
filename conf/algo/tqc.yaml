# @package _global_
# Truncated Quantile Critics (Kuznetsov et al., 2020) from TorchRL's TQCLoss (cbdpi/baselines/tqc.py).
# This file: sb3-contrib's TQC defaults; conf/algo_env/tqc_<env>.yaml: rl-baselines3-zoo's tuned
# values (hyperparams/tqc.yml). sb3-contrib's default is 2 critics, which the zoo's agents use;
# the TQC paper uses 5 (tqc.num_qvalue_nets=5).
algo: tqc
replay_buffer: {capacity: 1_000_000, batch_size: 256}
tqc:
  hidden: [256, 256]
  lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  init_alpha: 1.0
  target_entropy: auto
  num_qvalue_nets: 2     # critics (sb3-contrib's n_critics)
  num_quantiles: 25      # quantiles per critic
  drop_per_net: 2        # top quantiles dropped per critic from the pooled target (2 x 2 of 50)
  scale_lb: 0.1
