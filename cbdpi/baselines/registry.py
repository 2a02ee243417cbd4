"""``BASELINES[algo] = (make_actor_and_loss, make_updater)``: how ``cbdpi.builders`` builds each peer."""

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
