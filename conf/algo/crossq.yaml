# @package _global_
# CrossQ (Bhatt et al., ICLR 2024) from TorchRL's CrossQLoss with batch renormalisation
# (cbdpi/baselines/crossq.py). This file: the paper's settings (its reference implementation,
# sbx, and rl-baselines3-zoo's MuJoCo defaults): Adam lr 1e-3 with beta1 0.5, policy delay 3,
# BatchRenorm momentum 0.01 (flax's 0.99) and a warm-up of 100k training passes (sbx);
# conf/algo_env/crossq_<env>.yaml: the zoo's values for an env (hyperparams/crossq.yml).
# The paper's critics are 2 x 2048 wide (zoo MuJoCo) or 2 x 1024 (zoo BipedalWalker); 1024 is
# the default here, and the BipedalWalker file halves it for the CPU (docs/baselines.md).
algo: crossq
compile: false  # BatchRenorm's in-place statistics fail torch.compile's backward (docs/baselines.md)
replay_buffer: {capacity: 1_000_000, batch_size: 256}
crossq:
  actor_hidden: [256, 256]
  critic_hidden: [1024, 1024]
  lr: 1.0e-3
  adam_betas: [0.5, 0.999]
  gamma: 0.99
  init_alpha: 1.0
  target_entropy: auto
  num_qvalue_nets: 2
  policy_delay: 3
  scale_lb: 0.1
  renorm_momentum: 0.01
  renorm_warmup: 100_000
