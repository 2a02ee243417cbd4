# @package _global_
# SAC with rl-baselines3-zoo's tuned settings (the same code as algo=sac). This file holds
# Stable-Baselines3's SAC defaults; conf/algo_env/sac_zoo_<env>.yaml the zoo's tuned values for
# the envs it tuned (hyperparams/sac.yml). The zoo's BipedalWalker agent explores with gSDE
# (use_sde); ours with the plain Gaussian policy (docs/baselines.md).
algo: sac_zoo
replay_buffer: {capacity: 1_000_000, batch_size: 256}
sac:
  hidden: [256, 256]
  lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  init_alpha: 1.0        # SB3's ent_coef "auto" starts at 1
  target_entropy: auto
  num_qvalue_nets: 2
  scale_lb: 0.1
