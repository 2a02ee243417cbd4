# @package _global_
# The paper's exact hyper-parameters (4.2), on any env: what the rule (cbdpi/rule.py) and the env
# files would otherwise set is put back to the paper's values. Reproduction:
#   python train.py env=BipedalWalker-v3 +experiment=paper
critics: 16
replay_buffer: {capacity: 1_000_000, batch_size: 512}
schedule: {training_iterations: 1, critic_gradient_steps: 10, actor_gradient_steps: 10}
optim: {critic_lr: 1.0e-4, actor_lr: 1.0e-4}
network: {critic_hidden: [256], actor_hidden: [256], vae_hidden: [256], vae_latent: 8}
loss: {alpha: 0.1, actor_lambda: 0.1, rho: 4.0, num_greedy_samples: 200, num_vae_samples: 50}
actor: {num_candidates: 4096}
