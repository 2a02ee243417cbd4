"""The baselines CBDPI is compared with, each from TorchRL's own loss module, all driven by the
run's loop like CBDPI: ``BASELINES[algo] = (make_agent, make_updater)``.

- ``sac``: Soft Actor-Critic with the paper's settings (4.2); ``sac_zoo``: the same with
  rl-baselines3-zoo's tuned settings;
- ``tqc``: Truncated Quantile Critics; ``td3``: TD3; ``crossq``: CrossQ.
"""

from cbdpi.baselines.crossq import make_crossq_agent, make_crossq_updater
from cbdpi.baselines.sac import make_sac_agent, make_sac_updater
from cbdpi.baselines.td3 import make_td3_agent, make_td3_updater
from cbdpi.baselines.tqc import make_tqc_agent, make_tqc_updater

BASELINES = {
    "sac": (make_sac_agent, make_sac_updater),
    "sac_zoo": (make_sac_agent, make_sac_updater),
    "tqc": (make_tqc_agent, make_tqc_updater),
    "td3": (make_td3_agent, make_td3_updater),
    "crossq": (make_crossq_agent, make_crossq_updater),
}
