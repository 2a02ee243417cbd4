algo: cbdpi
label: null
critics: 4
seed: 1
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
  exp_name: ${algo}_${env.name}
  log_interval: 1000
  wandb:
    mode: offline
    project: cbdpi
    group: null
eval:
  interval: 1000
  episodes: 5
checkpoint:
  interval: 2000
sac: null
tqc: null
td3: null
crossq: null
