"""The baselines CBDPI is compared with, each from TorchRL's own loss module, all driven by the
run's loop like CBDPI (each module's ``make_<algo>_actor_and_loss`` and ``make_<algo>_updater``,
listed with CBDPI's in ``cbdpi.algorithms``; their settings: ``config``).

- ``sac``: Soft Actor-Critic with the paper's settings (4.2); ``sac_zoo``: the same with
  rl-baselines3-zoo's tuned settings;
- ``tqc``: Truncated Quantile Critics; ``td3``: TD3; ``crossq``: CrossQ.
"""
