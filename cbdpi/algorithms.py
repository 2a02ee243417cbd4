"""Every algorithm a run can train, by its ``algo=`` name (the config group ``conf/algo/``): how
to build its acting policy and loss, its updater, and what the run's first log line calls its
networks. Continuous BDPI's builders are in ``cbdpi.algo.build``, the peers' in
``cbdpi.baselines``; the rest of a run (env, collector, buffer, logger: ``cbdpi.builders``) is
the same for every algorithm."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from cbdpi.algo.build import make_cbdpi_actor_and_loss, make_cbdpi_updater
from cbdpi.baselines.config import BASELINE_SECTIONS
from cbdpi.baselines.crossq import make_crossq_actor_and_loss, make_crossq_updater
from cbdpi.baselines.sac import make_sac_actor_and_loss, make_sac_updater
from cbdpi.baselines.td3 import make_td3_actor_and_loss, make_td3_updater
from cbdpi.baselines.tqc import make_tqc_actor_and_loss, make_tqc_updater


@dataclass(frozen=True)
class Algorithm:
    """One ``algo=`` choice.

    ``make_actor_and_loss(cfg, env, device) -> (actor, loss)``: the acting policy (a TorchRL
    policy, observation -> action) and the loss module that holds every trained network, sized
    from the env's specs, on ``device``. ``make_updater(cfg, loss)``: what trains them,
    ``sample(buffer)`` and ``update(batch) -> metrics``. ``describe(cfg)``: its networks, as the
    run's first log line names them (``4 critics``, ``2 Q-networks``).
    """

    name: str
    make_actor_and_loss: Callable
    make_updater: Callable
    describe: Callable[..., str]


def critics(cfg) -> str:
    return f"{cfg.critics} critics"


def q_networks(cfg) -> str:
    return f"{cfg[BASELINE_SECTIONS[cfg.algo]].num_qvalue_nets} Q-networks"


ALGORITHMS = {
    algorithm.name: algorithm
    for algorithm in (
        Algorithm("cbdpi", make_cbdpi_actor_and_loss, make_cbdpi_updater, critics),
        Algorithm("sac", make_sac_actor_and_loss, make_sac_updater, q_networks),
        Algorithm("sac_zoo", make_sac_actor_and_loss, make_sac_updater, q_networks),  # the same SAC, tuned settings
        Algorithm("tqc", make_tqc_actor_and_loss, make_tqc_updater, q_networks),
        Algorithm("td3", make_td3_actor_and_loss, make_td3_updater, q_networks),
        Algorithm("crossq", make_crossq_actor_and_loss, make_crossq_updater, q_networks),
    )
}
