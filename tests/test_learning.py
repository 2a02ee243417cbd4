"""A short training run really improves on an easy task, using the parts without train.py:
actor + loss + schedule on a TorchRL env written in Python (not one of our configs)."""

import pytest
import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cbdpi.algo.actor import DiscriminatorActor, DiscriminatorNetwork
from cbdpi.algo.box import ActionBox
from cbdpi.algo.critics import CriticEnsemble
from cbdpi.algo.loss import CBDPILoss
from cbdpi.algo.updater import CBDPIUpdater
from cbdpi.algo.vae import ConditionalVAE
from conftest import ReachTargetEnv

pytestmark = pytest.mark.slow  # a learning run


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
