algo: cbdpi
label: cbdpi +search=cbdpi_Pendulum-v1 actor.num_candidates=4096 collector.init_random_frames=500
  critics=1 loss.actor_lambda=0.021919376927603207 loss.alpha=0.28463767204262413
  loss.gamma=0.98 loss.greedy_q=min loss.num_greedy_samples=50 loss.num_vae_samples=50
  loss.rho=5.514032755969506 optim.actor_lr=3.127707829750104e-05 optim.critic_lr=0.000308337553448177
  optim.vae_lr=0.00012049684170304765 replay_buffer.batch_size=64 schedule.actor_gradient_steps=2
  schedule.critic_gradient_steps=5
critics: 1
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
  critic_gradient_steps: 5
  actor_gradient_steps: 2
  vae_gradient_steps: 10
  actor_update: sequential
optim:
  critic_lr: 0.000308337553448177
  actor_lr: 3.127707829750104e-05
  vae_lr: 0.00012049684170304765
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
  alpha: 0.28463767204262413
  gamma: 0.98
  actor_lambda: 0.021919376927603207
  rho: 5.514032755969506
  num_greedy_samples: 50
  num_vae_samples: 50
  greedy_q: min
  stabilize: true
  clip_actor_targets: true
actor:
  kind: discriminator
  num_candidates: 4096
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
