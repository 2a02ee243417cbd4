"""A short training run really improves on an easy task, using the parts without train.py:
actor + loss + schedule on a TorchRL env written in Python (not one of our configs)."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Bounded, Composite, LazyTensorStorage, TensorDictReplayBuffer, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cbdpi.algo.actor import DiscriminatorActor, DiscriminatorNetwork
from cbdpi.algo.box import ActionBox
from cbdpi.algo.critics import CriticEnsemble
from cbdpi.algo.loss import CBDPILoss
from cbdpi.algo.updater import CBDPIUpdater
from cbdpi.algo.vae import ConditionalVAE

pytestmark = pytest.mark.slow  # a learning run


class ReachTargetEnv(EnvBase):
    """One-step task: observe a target t in [-1, 1]^2, act a, get -|a - t|^2, episode ends."""

    def __init__(self):
        super().__init__(batch_size=torch.Size([]))
        self.observation_spec = Composite(observation=Unbounded(shape=(2,)))
        self.action_spec = Bounded(low=-torch.ones(2), high=torch.ones(2), shape=(2,))
        self.reward_spec = Unbounded(shape=(1,))

    def _reset(self, tensordict=None):
        return TensorDict({"observation": torch.rand(2) * 2 - 1}, [])

    def _step(self, tensordict):
        target, action = tensordict["observation"], tensordict["action"]
        return TensorDict(
            {
                "observation": torch.rand(2) * 2 - 1,
                "reward": -(action - target).pow(2).sum().reshape(1),
                "done": torch.ones(1, dtype=torch.bool),
                "terminated": torch.ones(1, dtype=torch.bool),
            },
            [],
        )

    def _set_seed(self, seed):
        torch.manual_seed(seed)


def _eval(env, actor, episodes=200):
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return torch.stack([env.rollout(1, actor)["next", "reward"].sum() for _ in range(episodes)]).mean().item()


def test_short_training_run_improves_on_an_easy_task():
    env = ReachTargetEnv()
    box = ActionBox(env.action_spec.space.low, env.action_spec.space.high)
    actor_network = DiscriminatorNetwork(2, 2, [32])
    actor = DiscriminatorActor(actor_network, env.action_spec, num_candidates=256)
    loss = CBDPILoss(
        actor_network,
        CriticEnsemble(2, 2, 2, [32], rho=8.0),  # rewards span [-8, 0]
        ConditionalVAE(2, box, [32], latent_dim=2),
        box,
        num_greedy_samples=64,
        num_vae_samples=8,
    )
    updater = CBDPIUpdater(loss, batch_size=32, critic_lr=2e-3, actor_lr=2e-3, vae_lr=2e-3, vae_gradient_steps=2)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10_000))
    before = _eval(env, actor)
    collector = Collector(env, actor, frames_per_batch=1, total_frames=300, init_random_frames=100)
    for data in collector:
        buffer.extend(data.reshape(-1))
        if len(buffer) >= 100:
            updater.update(updater.sample(buffer))
    collector.shutdown()
    after = _eval(env, actor)
    # uniform actions score -2 * (1/3 + 1/3) = -1.33 on average; the greedy target is 0
    assert before < -0.9
    print(f"deterministic return before {before:.3f}, after {after:.3f}")
    assert after > -0.35, (before, after)
