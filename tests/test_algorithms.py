"""The registry of algorithms (``cbdpi.algorithms``): one entry for every choice of the config
group ``conf/algo/``, each building an acting policy and a loss from real env specs, and naming
the networks it built."""

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cbdpi.algorithms import ALGORITHMS
from cbdpi.baselines.config import BASELINE_SECTIONS
from cbdpi.builders import make_actor_and_loss, make_env, make_updater
from cbdpi.config import ALGOS
from conftest import ROOT, compose_config


def test_the_registry_has_one_entry_for_every_choice_of_the_algo_group():
    group = {path.stem for path in (ROOT / "conf" / "algo").glob("*.yaml")}
    assert set(ALGOS) == group
    assert set(ALGORITHMS) == group
    assert all(algorithm.name == name for name, algorithm in ALGORITHMS.items())


def _networks(algo, loss) -> int:
    """How many critics (CBDPI) or Q-networks (the peers) the loss holds."""
    return loss.critics.num_critics if algo == "cbdpi" else loss.num_qvalue_nets


@pytest.mark.parametrize(
    ("algo", "overrides"),
    [(algo, []) for algo in ALGOS] + [("cbdpi", ["+ablation=vae_actor"])],
    ids=[*ALGOS, "cbdpi-vae_actor"],
)
def test_every_algorithm_builds_for_pendulum_and_describes_its_networks(algo, overrides):
    # 3: neither CBDPI's Pendulum default (4 critics) nor the peers' (2 Q-networks)
    count = "critics=3" if algo == "cbdpi" else f"{BASELINE_SECTIONS[algo]}.num_qvalue_nets=3"
    cfg = compose_config(["env=Pendulum-v1", f"algo={algo}", "compile=false", count, *overrides])
    env = make_env(cfg.env, 0)
    actor, loss = make_actor_and_loss(cfg, env)
    assert make_updater(cfg, loss).batch_size == cfg.replay_buffer.batch_size
    space = env.action_spec.space
    for mode in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        with torch.no_grad(), set_exploration_type(mode):
            action = actor(env.reset())["action"]
        assert action.shape == space.low.shape and (action >= space.low).all() and (action <= space.high).all()
    assert _networks(algo, loss) == 3
    assert ALGORITHMS[algo].describe(cfg) == ("3 critics" if algo == "cbdpi" else "3 Q-networks")
    if algo == "cbdpi":  # the actor's objective is the configured one
        assert loss.actor_kind == ("vae" if overrides else "discriminator")
    env.close()
