hydra:
  run:
    dir: ${run_dir:${resume},outputs/${env.name}/${now:%Y-%m-%d_%H-%M-%S}}
  sweep:
    dir: /root/cbdpi-runs/search_cbdpi_InvertedPendulum-v5
    subdir: trial_${digest:${hydra.job.override_dirname}}/seed_${seed}
  launcher:
    _target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
    n_jobs: 2
    backend: null
    prefer: processes
    require: null
    verbose: 0
    timeout: null
    pre_dispatch: 2*n_jobs
    batch_size: auto
    temp_folder: null
    max_nbytes: null
    mmap_mode: r
  sweeper:
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: null
      consider_prior: true
      prior_weight: 1.0
      consider_magic_clip: true
      consider_endpoints: false
      n_startup_trials: 10
      n_ei_candidates: 24
      multivariate: false
      warn_independent_sampling: true
    _target_: hydra_plugins.cbdpi_study.ContinuingOptunaSweeper
    direction:
    - maximize
    - minimize
    storage: sqlite:///${hydra.sweep.dir}/optuna.db
    study_name: cbdpi_${env.name}
    n_trials: 20
    n_jobs: 2
    max_failure_rate: 1.0
    search_space: null
    params:
      loss.rho: tag(log, interval(1, 100))
      loss.alpha: interval(0.05, 1.0)
      loss.actor_lambda: interval(0.02, 0.5)
      loss.gamma: choice(0.95, 0.98, 0.99)
      loss.greedy_q: choice(min, q_a)
      optim.critic_lr: tag(log, interval(3e-5, 3e-3))
      optim.actor_lr: tag(log, interval(3e-5, 3e-3))
      optim.vae_lr: tag(log, interval(3e-5, 3e-3))
      collector.init_random_frames: choice(500, 1000, 2000)
      critics: choice(1, 2, 4)
      replay_buffer.batch_size: choice(64, 128, 256)
      schedule.critic_gradient_steps: choice(2, 5, 10)
      schedule.actor_gradient_steps: choice(2, 5, 10)
      loss.num_greedy_samples: choice(25, 50, 100, 200)
      loss.num_vae_samples: choice(5, 10, 25, 50)
      actor.num_candidates: choice(256, 1024, 4096)
    custom_search_space: null
    seeds:
    - 0
    - 1
    - 2
  help:
    app_name: cbdpi
    header: 'Continuous BDPI (train.py): python train.py [SETTING=VALUE ...]; -m for
      a sweep'
    footer: 'Every setting: docs/configuration.md; python train.py --cfg job --resolve
      prints the composed configuration.'
    template: "${hydra.help.header}\n\nMain settings (defaults: the paper's BipedalWalker-v3\
      \ configuration, section 4.2):\n  env=NAME                    an env file of\
      \ conf/env/ (its hyper-parameters), or env.name=<Gym id>\n  algo=cbdpi|sac|sac_zoo|tqc|td3|crossq\
      \   Continuous BDPI, or a baseline (docs/baselines.md)\n  critics=16       \
      \           number of critics Nc\n  seed=0                      seeds the run;\
      \ evaluations replay the same start states\n  collector.total_frames=N    env\
      \ steps to train for\n  replay_buffer.batch_size=N  experiences per critic per\
      \ update\n  loss.rho=4                  advantage range of the dueling critics\
      \ (scale it to the rewards)\n  loss.alpha=0.1              critic learning rate\
      \ of Eq. 4\n  compile=true                torch.compile the update (falls back\
      \ to eager without a C++ compiler)\n  precision=fp32|bf16         bf16: the\
      \ critic fits' matmuls on the bf16 units\n  threads=N                   torch\
      \ threads (give parallel runs threads=1)\n  device=auto|cpu|cuda        where\
      \ the networks and updates run\n  logger.backend=csv|wandb|tensorboard|none\n\
      \  eval.interval=N eval.episodes=10\n  checkpoint.interval=N       frames between\
      \ checkpoints\n  resume=RUN_DIR              continue a run from its last checkpoint\n\
      \nConfig groups (GROUP=OPTION):\n$APP_CONFIG_GROUPS\n\n${hydra.help.footer}"
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks:
    note_new_directories:
      _target_: cbdpi.run_dir.NoteNewDirectories
  output_subdir: ${hydra_subdir:${resume},${now:%Y-%m-%d_%H-%M-%S},${hydra.runtime.output_dir}}
  overrides:
    hydra:
    - hydra.sweep.dir=/root/cbdpi-runs/search_cbdpi_InvertedPendulum-v5
    - hydra/launcher=joblib
    - hydra.launcher.n_jobs=2
    - hydra.mode=MULTIRUN
    task:
    - loss.rho=2.520626378291949
    - loss.alpha=0.20406910494527375
    - loss.actor_lambda=0.07455687565634442
    - loss.gamma=0.95
    - loss.greedy_q=q_a
    - optim.critic_lr=0.0023434151227720262
    - optim.actor_lr=0.001390802026903003
    - optim.vae_lr=0.0006602654603466827
    - collector.init_random_frames=1000
    - critics=4
    - replay_buffer.batch_size=64
    - schedule.critic_gradient_steps=10
    - schedule.actor_gradient_steps=5
    - loss.num_greedy_samples=100
    - loss.num_vae_samples=25
    - actor.num_candidates=4096
    - +search=cbdpi_InvertedPendulum-v5
    - seed=0
  job:
    name: train
    chdir: null
    override_dirname: +search=cbdpi_InvertedPendulum-v5,actor.num_candidates=4096,collector.init_random_frames=1000,critics=4,loss.actor_lambda=0.07455687565634442,loss.alpha=0.20406910494527375,loss.gamma=0.95,loss.greedy_q=q_a,loss.num_greedy_samples=100,loss.num_vae_samples=25,loss.rho=2.520626378291949,optim.actor_lr=0.001390802026903003,optim.critic_lr=0.0023434151227720262,optim.vae_lr=0.0006602654603466827,replay_buffer.batch_size=64,schedule.actor_gradient_steps=5,schedule.critic_gradient_steps=10
    id: train_12
    num: 12
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys:
        - seed
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /root/cbdpi-study
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /root/cbdpi-study/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: /root/cbdpi-runs/search_cbdpi_InvertedPendulum-v5/trial_e17c4e0d3ba0/seed_0
    choices:
      search: cbdpi_InvertedPendulum-v5
      algo: cbdpi
      env: InvertedPendulum-v5
      algo_env: cbdpi_InvertedPendulum-v5
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: cbdpi_study
      hydra/sweeper/sampler: tpe
      hydra/launcher: joblib
      hydra/output: default
  verbose: false
