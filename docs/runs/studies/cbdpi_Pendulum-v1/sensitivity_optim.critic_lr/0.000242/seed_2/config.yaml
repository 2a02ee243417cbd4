algo: cbdpi
label: cbdpi actor.num_candidates=256 collector.init_random_frames=1000 critics=4
  eval.episodes=10 loss.actor_lambda=0.24745814753742693 loss.alpha=0.49661994016435085
  loss.gamma=0.95 loss.greedy_q='min' loss.num_greedy_samples=100 loss.num_vae_samples=5
  loss.rho=99.32092281626825 optim.actor_lr=0.0028768555391824164 optim.critic_lr=0.000242
  optim.vae_lr=0.0018079440047413374 replay_buffer.batch_size=64 schedule.actor_gradient_steps=10
  schedule.critic_gradient_steps=5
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
  init_random_frames: 1000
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
  actor_gradient_steps: 10
  vae_gradient_steps: 10
  actor_update: sequential
optim:
  critic_lr: 0.000242
  actor_lr: 0.0028768555391824164
  vae_lr: 0.0018079440047413374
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
  alpha: 0.49661994016435085
  gamma: 0.95
  actor_lambda: 0.24745814753742693
  rho: 99.32092281626825
  num_greedy_samples: 100
  num_vae_samples: 5
  greedy_q: min
  stabilize: true
  clip_actor_targets: true
actor:
  kind: discriminator
  num_candidates: 256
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
    group: /root/cbdpi-runs/search_cbdpi_Pendulum-v1/sensitivity_optim.critic_lr
eval:
  interval: 500
  episodes: 10
checkpoint:
  interval: 2000
sac: null
tqc: null
td3: null
crossq: null
