# Continuous BDPI. Defaults = the paper's BipedalWalker-v3 hyper-parameters (section 4.2);
# each env file under conf/env/ may override some of them for its env (see the README).
defaults:
  - base_config             # the schema (cbdpi/config.py): every setting's type, checked while composing
  - _self_
  - env: BipedalWalker-v3   # after _self_: an env file overrides the defaults below
  - algo: cbdpi             # cbdpi | sac | sac_zoo | tqc | td3 | crossq; after env, so a baseline sets its own buffer/batch
  - optional algo_env: ${algo}_${env}  # conf/algo_env/<algo>_<env>.yaml: a baseline's tuned settings for that env, where published

critics: 16            # Nc, number of critics (4.2: 16)
seed: 0
label: null            # the run's name in the analysis (null: the algo and the command line's overrides that change what it measures)
compile: true          # torch.compile the candidate evaluations and the training losses
precision: fp32        # fp32 | bf16: the critic fits' matmuls in bf16 (fp32 weights, moments, targets)
threads: null          # torch intra-op threads (null: torch's default, one per core)
device: auto           # auto (cuda if there is a GPU) | cpu | cuda | cuda:N
resume: null           # a run directory: continue that run from its last checkpoint; auto: the run's own directory decides (start / continue / finished)

env:                   # the env file (conf/env/) gives name/constructor/kwargs
  num_envs: 1          # >1: that many copies per collector (SerialEnv, or ParallelEnv if parallel)
  parallel: false
  observation_keys: null  # entries to concatenate into "observation" (e.g. DeepMind Control)
  max_episode_steps: null
  new_world_per_episode: auto  # true: a new simulator at every reset (auto: Box2D envs that do not render; their world outlives an episode)
  kwargs: {}

collector:
  total_frames: 1_000_000
  frames_per_batch: 1  # env steps collected between updates (the paper updates every step)
  init_random_frames: 1000   # uniform-random warm-up steps (the paper gives none; 10)
  num_collectors: 1    # >1: that many collector processes (TorchRL's process backend)

replay_buffer:
  capacity: 1_000_000  # 4.2: at most 1M experiences
  batch_size: 512      # N, experiences per critic (4.2)
  memmap: false        # store on disk (memory-mapped) under the run directory
  device: cpu          # cpu | auto: the run's device (on a GPU: no host-device copy per batch) | cuda | cuda:N

schedule:
  updates_per_batch: 1      # Algorithm-1 passes after each collected batch
  training_iterations: 1    # N_t (4.2: 1)
  critic_gradient_steps: 10 # 4.2: 10 full-batch steps per training iteration
  actor_gradient_steps: 10  # 4.2: 10
  vae_gradient_steps: 10    # not given by the paper (5): same as the others
  actor_update: sequential  # sequential (Algorithm 1) | batched (one fit on all critics' batches)

optim:
  critic_lr: 1.0e-4    # Adam (4.2)
  actor_lr: 1.0e-4
  vae_lr: 1.0e-4       # not given by the paper (5): same as the others

network:
  critic_hidden: [256]   # 4.2: one hidden layer of 256 (V and Ã streams each)
  actor_hidden: [256]
  vae_hidden: [256]      # encoder and decoder each
  vae_latent: 8
  dueling: true          # false: plain Q(s,a) MLP (the ablation of 4.3)

loss:
  alpha: 0.1             # critic learning rate of Eq. 4 (4.2)
  gamma: 0.99            # not stated by the paper (13)
  actor_lambda: 0.1      # lambda of Eq. 5 (4.2)
  rho: ${rule:loss.rho}  # advantage range of the dueling head (3.2.2; 4.2: 4): the rule scales it to the rewards (cbdpi/rule.py)
  num_greedy_samples: 200  # uniform actions per state for the greedy step (4.2)
  num_vae_samples: 50      # decoder samples per next state for V(s') (4.2)
  greedy_q: min          # min (3.3's equation) | q_a (Algorithm 1)
  stabilize: true        # 3.2.1; false is the ablation of 4.3
  clip_actor_targets: true  # clip Eq. 5 targets to [0, 1]

actor:
  kind: discriminator    # discriminator (3.3) | vae: a conditional VAE fit on the greedy actions (4.3's ablation)
  num_candidates: 4096   # uniform candidates per action (4.2)
  on_reject: proportional  # none accepted: proportional | best | uniform

vae:
  kl_reduction: mean     # mean (BCQ, Eq. 3's 1/N) | sum over latent dims
  clip_actions: true     # clip decoded actions to the action box
  latent_clip: null      # e.g. 0.5 to clip prediction noise as BCQ does; null = N(0,1) (3.1.1)

logger:
  backend: csv           # csv | wandb | tensorboard | none
  exp_name: ${algo}_${env.name}
  log_interval: 1000     # frames between training-metric logs
  wandb:
    mode: offline        # offline never needs an account or network; "online" to sync
    project: cbdpi
    group: null

eval:
  interval: 10_000       # frames between deterministic evaluations (0: never)
  episodes: 10           # the same start states at every evaluation (cbdpi/evaluation.py)

checkpoint:
  interval: 50_000       # frames between checkpoints (0: only at the end and on SIGINT/SIGTERM)
  keep: 2                # checkpoints kept: a newest one that fails its digest falls back to the one before

hydra:
  run:  # a resumed run continues in its own directory (cbdpi.config's resolvers)
    dir: ${run_dir:${resume},outputs/${env.name}/${now:%Y-%m-%d_%H-%M-%S}}
  # .hydra/ for a run that starts; a continuation's record is .hydra/resume-<time>/, written by
  # the run once it is built
  output_subdir: ${output_subdir:${resume},${hydra.runtime.output_dir}}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}   # each job's overrides: <subdir>/.hydra/overrides.yaml
  help:  # python train.py --help
    app_name: cbdpi
    header: "Continuous BDPI (train.py): python train.py [SETTING=VALUE ...]; -m for a sweep"
    footer: "Every setting: docs/configuration.md; python train.py --cfg job --resolve prints the composed configuration."
    template: |-
      ${hydra.help.header}

      Main settings (defaults: the paper's BipedalWalker-v3 configuration, section 4.2):
        env=NAME                    an env file of conf/env/ (its hyper-parameters), or env.name=<Gym id>
        algo=cbdpi|sac|sac_zoo|tqc|td3|crossq   Continuous BDPI, or a baseline (docs/baselines.md)
        critics=16                  number of critics Nc
        seed=0                      seeds the run; evaluations replay the same start states
        collector.total_frames=N    env steps to train for
        replay_buffer.batch_size=N  experiences per critic per update
        loss.rho=4                  advantage range of the dueling critics (scale it to the rewards)
        loss.alpha=0.1              critic learning rate of Eq. 4
        compile=true                torch.compile the update (falls back to eager without a C++ compiler)
        precision=fp32|bf16         bf16: the critic fits' matmuls on the bf16 units
        threads=N                   torch threads (give parallel runs threads=1)
        device=auto|cpu|cuda        where the networks and updates run
        logger.backend=csv|wandb|tensorboard|none
        eval.interval=N eval.episodes=10
        checkpoint.interval=N       frames between checkpoints
        resume=RUN_DIR              continue a run from its last checkpoint

      Config groups (GROUP=OPTION):
      $APP_CONFIG_GROUPS

      ${hydra.help.footer}
