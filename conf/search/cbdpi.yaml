# @package _global_
# A hyper-parameter study of CBDPI with Hydra's Optuna sweeper (TPE), over the settings the paper
# leaves open or names as untuned, at a cost that fits a 2-core machine: the structural settings
# (critics, batch size, gradient steps) up to the env file's 4 x 256 x 10, whose trials take ~10
# minutes of one core (8 critics x 512 x 10 took ~30); trials run two at a time, each pair as long
# as its slower trial:
#   python train.py -m hydra/sweeper=optuna +search=cbdpi env=Pendulum-v1 hydra/launcher=joblib hydra.launcher.n_jobs=2
# The objective is the mean of a run's evaluation returns (summary.json's "objective": the area
# under its evaluation curve, which rewards learning early as well as well). The study lives in
# <sweep dir>/optuna.db; the same command after a stop continues it (hydra_plugins/cbdpi_study), each trial
# in a directory named after its settings, continued by resume=auto.
defaults:
  - override /hydra/sweeper: optuna
resume: auto
threads: 1
collector: {total_frames: 5000}   # Pendulum: 4-10 min a trial on one core (docs/results.md)
eval: {interval: 1000, episodes: 5}
checkpoint: {interval: 2000}
hydra:
  sweep:
    dir: multirun/search_cbdpi_${env.name}
    subdir: trial_${digest:${hydra.job.override_dirname}}
  sweeper:
    _target_: hydra_plugins.cbdpi_study.ContinuingOptunaSweeper
    sampler: {seed: 0}
    direction: maximize
    study_name: cbdpi_${env.name}
    storage: sqlite:///${hydra.sweep.dir}/optuna.db
    n_trials: 16          # complete trials the study holds when it ends (not per launch)
    n_jobs: 2             # trials asked at once (run in parallel with hydra/launcher=joblib)
    params:
      loss.rho: tag(log, interval(1, 100))
      loss.alpha: interval(0.05, 1.0)
      loss.actor_lambda: interval(0.02, 0.5)
      critics: choice(2, 4)
      replay_buffer.batch_size: choice(128, 256)
      optim.critic_lr: tag(log, interval(3e-5, 1e-3))
      optim.actor_lr: tag(log, interval(3e-5, 1e-3))
      loss.gamma: choice(0.95, 0.98, 0.99)
      schedule.critic_gradient_steps: choice(5, 10)
