# @package _global_
# rl-baselines3-zoo hyperparams/crossq.yml, Pendulum-v1: policy delay 2, actor and critic [256, 256].
crossq: {tuned_for: Pendulum-v1, policy_delay: 2, actor_hidden: [256, 256], critic_hidden: [256, 256]}