"""Host data reaches an agent on another device: the replay buffer and the envs stay on the host
(the collector stores there), so the updates and the evaluation move what they read. ``meta``
stands in for a GPU: a tensor it holds has a device and a shape but no data."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import GymEnv, InitTracker, TransformedEnv

from cbdpi.baselines.config import BASELINE_SECTIONS
from cbdpi.baselines.updater import Phase
from cbdpi.builders import make_actor_and_loss, make_replay_buffer, make_updater
from cbdpi.evaluation import evaluate
from conftest import compose_config

SMALL = ["env=Pendulum-v1", "critics=2", "compile=false", "network.critic_hidden=[8]"]


@pytest.fixture(scope="module")
def host_buffer():
    env = TransformedEnv(GymEnv("Pendulum-v1"), InitTracker())
    buffer = make_replay_buffer(compose_config(SMALL))
    buffer.extend(env.rollout(40, break_when_any_done=False).reshape(-1))
    return env, buffer


def test_cbdpi_reads_a_host_batch_on_its_device(host_buffer):
    env, buffer = host_buffer
    cfg = compose_config([*SMALL, "replay_buffer.batch_size=8"])
    _, loss = make_actor_and_loss(cfg, env, "meta")
    batch = make_updater(cfg, loss).sample(buffer)
    assert batch["observation"].device.type == "cpu"
    tensors = loss.batch_tensors(batch)
    assert {t.device.type for t in tensors.values()} == {"meta"}
    assert tensors["obs"].shape == (2, 8, 3) and tensors["reward"].shape == (2, 8)


@pytest.mark.parametrize("algo", sorted(BASELINE_SECTIONS))
def test_a_baseline_moves_its_batch_to_its_device(host_buffer, algo):
    env, buffer = host_buffer
    cfg = compose_config([*SMALL, f"algo={algo}", "replay_buffer.batch_size=8"])
    updater = make_updater(cfg, make_actor_and_loss(cfg, env)[1])
    seen = []

    def spy(batch):  # TorchRL's losses cannot even be built on meta (they read values)
        seen.append(batch["observation"].device.type)
        return {}

    updater.device = torch.device("meta")
    updater.phases = [Phase("spy", spy)]
    updater.update(updater.sample(buffer))
    assert seen == ["meta"]


def test_evaluation_acts_on_the_policys_device_and_steps_the_env_on_its_own():
    env = TransformedEnv(GymEnv("Pendulum-v1"), InitTracker())
    seen = []

    def policy(td):  # a policy on meta: reads its input there, hands back a host action
        seen.append(td["observation"].device.type)
        return TensorDict(action=torch.zeros(1))

    assert evaluate(env, policy, episodes=1, seed=0, max_steps=5, policy_device="meta") < 0
    assert seen == ["meta"] * 5
    seen.clear()
    evaluate(env, policy, episodes=1, seed=0, max_steps=2)  # no device: the env's tensors as they are
    assert seen == ["cpu"] * 2
