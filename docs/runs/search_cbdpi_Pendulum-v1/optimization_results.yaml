name: optuna
best_params:
  critics: 2
  loss.actor_lambda: 0.3093264205143891
  loss.alpha: 0.7294298980537985
  loss.gamma: 0.98
  loss.rho: 12.520653814999466
  optim.actor_lr: 0.000880365044586191
  optim.critic_lr: 0.0006842005252111361
  replay_buffer.batch_size: 128
  schedule.critic_gradient_steps: 10
best_value: -364.4730093059106
