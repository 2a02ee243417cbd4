"""The places cbdpi uses what TorchRL and Hydra do not make public, each read in one adapter:
these tests fail when the library changes what the adapter reads."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector

from cbdpi.builders import make_env
from cbdpi.collector_state import collector_carrier, collector_progress, restore_collector_progress
from cbdpi.hydra_internals import parse_flags, sweep_jobs
from conftest import compose_config


def _collector(total_frames=20, init_random_frames=8):
    cfg = compose_config(["env=Pendulum-v1"])
    env = make_env(cfg.env, 0)
    linear = torch.nn.Linear(env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1])
    torch.nn.init.zeros_(linear.weight), torch.nn.init.zeros_(linear.bias)
    policy = TensorDictModule(linear, in_keys=["observation"], out_keys=["action"])  # zero actions
    return Collector(env, policy, frames_per_batch=4, total_frames=total_frames, init_random_frames=init_random_frames)


def test_the_collector_steps_from_the_carrier_the_adapter_reads():
    collector = _collector()
    carrier = collector_carrier(collector)
    assert carrier is not None and "observation" in carrier.keys()
    carrier.set("observation", torch.full_like(carrier["observation"], 0.25))
    batch = next(iter(collector))
    # the batch's first step starts from what was put into the carrier: a resumed episode goes on
    assert torch.equal(batch["observation"][0], torch.full_like(batch["observation"][0], 0.25))
    collector.shutdown()


def test_a_collector_built_for_the_whole_run_continues_from_the_progress_it_is_given():
    stopped = _collector()
    for _ in zip(range(3), stopped):  # 12 of 20 frames, the 8 random ones among them
        pass
    progress = collector_progress(stopped)
    assert progress["frames"] == 12
    under_way = collector_carrier(stopped)[("collector", "traj_ids")].clone()
    stopped.shutdown()
    continued = _collector()
    restore_collector_progress(continued, progress)
    batches = list(continued)
    assert len(batches) == 2  # the 8 frames left, not the 20 of a new run
    # the episode under way goes on under its own trajectory id (TorchRL would give it a new one)
    assert torch.equal(batches[0]["collector", "traj_ids"][0], under_way)
    # past the warm-up: the policy's (zero) actions, not random ones
    assert all(bool((batch["action"] == 0).all()) for batch in batches)
    continued.shutdown()


def test_hydras_flags_and_sweep_split_read_as_train_py_needs():
    args = parse_flags(["-m", "critics=1,2", "seed=0,1", "--cfg", "job", "--unknown-flag"])
    assert args.multirun and args.cfg == "job" and args.overrides == ["critics=1,2", "seed=0,1"]
    assert not parse_flags(["critics=3"]).multirun and parse_flags(["--help"]).help
    from hydra.core.override_parser.overrides_parser import OverridesParser

    overrides = OverridesParser.create().parse_overrides(["critics=1,2", "seed=0,1", "env=Pendulum-v1"])
    assert sweep_jobs(overrides) == [
        ["critics=1", "seed=0", "env=Pendulum-v1"],
        ["critics=1", "seed=1", "env=Pendulum-v1"],
        ["critics=2", "seed=0", "env=Pendulum-v1"],
        ["critics=2", "seed=1", "env=Pendulum-v1"],
    ]
