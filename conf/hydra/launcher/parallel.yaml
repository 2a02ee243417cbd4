# `python train.py -m hydra/launcher=parallel hydra.launcher.n_jobs=2 seed=0,1,2`: Hydra's joblib
# launcher (the same settings: n_jobs runs at a time on this machine), whose stop loses nothing. On
# SIGTERM, SIGUSR2 or Ctrl-C every run in flight saves a checkpoint, no further job starts and the
# multirun exits 75; the same command continues it (hydra_plugins/cbdpi_parallel, docs/running.md).
defaults:
  - joblib

_target_: hydra_plugins.cbdpi_parallel.ParallelLauncher
