algo: cbdpi
label: cbdpi actor.num_candidates=4096 collector.init_random_frames=500 critics=4
  eval.episodes=5 loss.actor_lambda=0.04052551765723139 loss.alpha=0.3361422591473916
  loss.gamma=0.95 loss.greedy_q='min' loss.num_greedy_samples=25 loss.num_vae_samples=5
  loss.rho=1.51 optim.actor_lr=4.926472139191286e-05 optim.critic_lr=0.0014192406040315602
  optim.vae_lr=0.0028297757650666577 replay_buffer.batch_size=128 schedule.actor_gradient_steps=5
  schedule.critic_gradient_steps=10
critics: 4
seed: 2
compile: true
threads: 1
device: auto
precision: fp32
resume: auto
env:
  name: InvertedPendulum-v5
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
  batch_size: 128
  memmap: false
  device: cpu
schedule:
  updates_per_batch: 1
  training_iterations: 1
  critic_gradient_steps: 10
  actor_gradient_steps: 5
  vae_gradient_steps: 10
  actor_update: sequential
optim:
  critic_lr: 0.0014192406040315602
  actor_lr: 4.926472139191286e-05
  vae_lr: 0.0028297757650666577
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
  alpha: 0.3361422591473916
  gamma: 0.95
  actor_lambda: 0.04052551765723139
  rho: 1.51
  num_greedy_samples: 25
  num_vae_samples: 5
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
  exp_name: cbdpi_InvertedPendulum-v5
  log_interval: 1000
  wandb:
    mode: offline
    project: cbdpi
    group: /root/cbdpi-runs/search_cbdpi_InvertedPendulum-v5/sensitivity_loss.rho
eval:
  interval: 1000
  episodes: 5
checkpoint:
  interval: 2000
sac: null
tqc: null
td3: null
crossq: null
