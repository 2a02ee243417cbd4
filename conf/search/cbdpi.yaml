# @package _global_
# A hyper-parameter study of CBDPI (Hydra's Optuna sweeper, TPE, through hydra_plugins/cbdpi_study):
# every trial runs the same 3 seeds, and its objectives are their mean area under the evaluation
# curve (summary.json's "objective": it rewards learning early as well as well) and the GFLOPs
# one env step of training costs (cbdpi.cost), so the study holds a Pareto front of return against
# compute. hydra.sweeper.direction=maximize makes it a single-objective study.
#   python train.py -m +search=cbdpi env=Pendulum-v1 hydra/launcher=parallel hydra.launcher.n_jobs=2
# The search space: the settings the paper leaves open or does not tune (docs/algorithm.md's
# choices) and the cost knobs (critics, batch, gradient steps, greedy, VAE and acting samples).
# A budget per env: conf/search/cbdpi_<env>.yaml. The study lives in <sweep dir>/optuna.db; the same
# command after a stop continues it, each seed of a trial in <sweep dir>/trial_<digest>/seed_<n>,
# continued by resume=auto.
defaults:
  - override /hydra/sweeper: cbdpi_study
resume: auto
threads: 1
collector: {total_frames: 5000}
eval: {interval: 500, episodes: 10}
checkpoint: {interval: 2000}
hydra:
  job:
    config:
      override_dirname:
        exclude_keys: [seed]   # a trial's seeds share its directory
  sweep:
    dir: multirun/search_cbdpi_${env.name}
    subdir: trial_${digest:${hydra.job.override_dirname}}/seed_${seed}
  sweeper:
    direction: [maximize, minimize]   # mean evaluation AUC, GFLOPs per env step
    seeds: [0, 1, 2]
    study_name: cbdpi_${env.name}
    storage: sqlite:///${hydra.sweep.dir}/optuna.db
    n_trials: 20          # complete trials the study holds when it ends (not per launch)
    n_jobs: 2             # trials asked at once: 2 x 3 seeds run through the launcher
    max_failure_rate: 1.0 # a trial that diverges is recorded as failed; the study goes on
    params:
      # the paper's scalars (4.2) and the ones it leaves open (docs/algorithm.md, choices 1, 5, 9, 10, 13)
      loss.rho: tag(log, interval(1, 100))
      loss.alpha: interval(0.05, 1.0)
      loss.actor_lambda: interval(0.02, 0.5)
      loss.gamma: choice(0.95, 0.98, 0.99)
      loss.greedy_q: choice(min, q_a)
      optim.critic_lr: tag(log, interval(3e-5, 3e-3))
      optim.actor_lr: tag(log, interval(3e-5, 3e-3))
      optim.vae_lr: tag(log, interval(3e-5, 3e-3))
      collector.init_random_frames: choice(500, 1000, 2000)
      # the cost knobs, up to 4 critics x 256 x 10 steps, the Pendulum-v1 and InvertedPendulum-v5 files'
      # cost (~0.1 s an update on one core: a trial of 8 critics x 256 x 5/10 steps ran at under 1
      # update/s beside another, hours a seed)
      critics: choice(1, 2, 4)
      replay_buffer.batch_size: choice(64, 128, 256)
      schedule.critic_gradient_steps: choice(2, 5, 10)
      schedule.actor_gradient_steps: choice(2, 5, 10)
      loss.num_greedy_samples: choice(25, 50, 100, 200)
      loss.num_vae_samples: choice(5, 10, 25, 50)
      actor.num_candidates: choice(256, 1024, 4096)
