hydra:
  run:
    dir: ${run_dir:${resume},outputs/${env.name}/${now:%Y-%m-%d_%H-%M-%S}}
  sweep:
    dir: /root/cbdpi-runs/search_cbdpi_InvertedPendulum-v5/sensitivity_loss.num_vae_samples
    subdir: ${loss.num_vae_samples}/seed_${seed}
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
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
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
    - hydra.sweep.dir=/root/cbdpi-runs/search_cbdpi_InvertedPendulum-v5/sensitivity_loss.num_vae_samples
    - hydra.sweep.subdir=${loss.num_vae_samples}/seed_${seed}
    - hydra/launcher=joblib
    - hydra.launcher.n_jobs=2
    - hydra.mode=MULTIRUN
    task:
    - env=InvertedPendulum-v5
    - collector.total_frames=5000
    - eval.interval=1000
    - eval.episodes=5
    - checkpoint.interval=2000
    - threads=1
    - resume=auto
    - actor.num_candidates=4096
    - collector.init_random_frames=500
    - critics=4
    - loss.actor_lambda=0.04052551765723139
    - loss.alpha=0.3361422591473916
    - loss.gamma=0.95
    - loss.greedy_q='min'
    - loss.num_greedy_samples=25
    - loss.rho=4.520114894989156
    - optim.actor_lr=4.926472139191286e-05
    - optim.critic_lr=0.0014192406040315602
    - optim.vae_lr=0.0028297757650666577
    - replay_buffer.batch_size=128
    - schedule.actor_gradient_steps=5
    - schedule.critic_gradient_steps=10
    - loss.num_vae_samples=10
    - seed=2
  job:
    name: train
    chdir: null
    override_dirname: actor.num_candidates=4096,checkpoint.interval=2000,collector.init_random_frames=500,collector.total_frames=5000,critics=4,env=InvertedPendulum-v5,eval.episodes=5,eval.interval=1000,loss.actor_lambda=0.04052551765723139,loss.alpha=0.3361422591473916,loss.gamma=0.95,loss.greedy_q='min',loss.num_greedy_samples=25,loss.num_vae_samples=10,loss.rho=4.520114894989156,optim.actor_lr=4.926472139191286e-05,optim.critic_lr=0.0014192406040315602,optim.vae_lr=0.0028297757650666577,replay_buffer.batch_size=128,resume=auto,schedule.actor_gradient_steps=5,schedule.critic_gradient_steps=10,seed=2,threads=1
    id: train_2
    num: 2
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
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
    output_dir: /root/cbdpi-runs/search_cbdpi_InvertedPendulum-v5/sensitivity_loss.num_vae_samples/10/seed_2
    choices:
      algo: cbdpi
      env: InvertedPendulum-v5
      algo_env: cbdpi_InvertedPendulum-v5
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: joblib
      hydra/output: default
  verbose: false
