algo: cbdpi
label: cbdpi +search=cbdpi_Pendulum-v1 actor.num_candidates=1024 collector.init_random_frames=500
  critics=4 loss.actor_lambda=0.39315562968740153 loss.alpha=0.7897606261440482 loss.gamma=0.99
  loss.greedy_q=q_a loss.num_greedy_samples=25 loss.num_vae_samples=10 loss.rho=24.773905888108988
  optim.actor_lr=0.000249363578822309 optim.critic_lr=7.434124244924925e-05 optim.vae_lr=3.684222556936849e-05
  replay_buffer.batch_size=64 schedule.actor_gradient_steps=10 schedule.critic_gradient_steps=10
critics: 4
seed: 2
compile: true
threads: 1
device: auto
precision: fp32
resume: auto
env:
  name: Pendulum-v1
  constructor: torchrl.envs.GymEnv
  kwargs: {}
  max_episode_steps: null
  num_envs: 1
  parallel: false
  observation_keys: null
  new_world_per_episode: auto
collector:
  total_frames: 5000
  frames_per_batch: 1
  init_random_frames: 500
  num_collectors: 1
replay_buffer:
  capacity: 1000000
  batch_size: 64
  memmap: false
  device: cpu
schedule:
  updates_per_batch: 1
  training_iterations: 1
  critic_gradient_steps: 10
  actor_gradient_steps: 10
  vae_gradient_steps: 10
  actor_update: sequential
optim:
  critic_lr: 7.434124244924925e-05
  actor_lr: 0.000249363578822309
  vae_lr: 3.684222556936849e-05
network:
  critic_hidden:
  - 256
  actor_hidden:
  - 256
  vae_hidden:
  - 256
  vae_latent: 8
  dueling: true
loss:
  alpha: 0.7897606261440482
  gamma: 0.99
  actor_lambda: 0.39315562968740153
  rho: 24.773905888108988
  num_greedy_samples: 25
  num_vae_samples: 10
  greedy_q: q_a
  stabilize: true
  clip_actor_targets: true
actor:
  kind: discriminator
  num_candidates: 1024
  on_reject: proportional
vae:
  kl_reduction: mean
  clip_actions: true
  latent_clip: null
logger:
  backend: csv
  exp_name: cbdpi_Pendulum-v1
  log_interval: 1000
  wandb:
    mode: offline
    project: cbdpi
    group: /root/cbdpi-runs/search_cbdpi_Pendulum-v1
eval:
  interval: 500
  episodes: 10
checkpoint:
  interval: 2000
sac: null
tqc: null
td3: null
crossq: null
