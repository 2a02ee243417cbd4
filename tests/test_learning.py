"""A short training run really improves: with the parts alone (actor + loss + schedule) on an easy
TorchRL env written in Python, and through ``train()`` (collector, replay buffer, updates and the
evaluation protocol of a real run) on Pendulum-v1."""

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
from cbdpi.builders import make_actor_and_loss, make_env
from cbdpi.evaluation import episode_means, evaluate_run_policy
from cbdpi.run import train
from conftest import ReachTargetEnv, compose_config

pytestmark = pytest.mark.slow  # a learning run


def _eval(env, actor, episodes=200):
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return torch.stack([env.rollout(1, actor)["next", "reward"].sum() for _ in range(episodes)]).mean().item()


@pytest.fixture
def one_thread():
    """Small networks: one torch thread is as fast, and a busy machine's other processes do not
    stall an OpenMP pool (with two threads beside other jobs, an update here took 10x as long)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_short_training_run_improves_on_an_easy_task(one_thread):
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


# CBDPI sized for one core (about a minute beside other jobs): the settings of a study trial that
# learned Pendulum by 2000-2500 frames on each of its 3 seeds (critic Adam lr 2.3e-3, alpha 0.56,
# gamma 0.95, rho 16.9, 5 critic steps of batch 64, 4 critics), made cheaper where that did not
# slow the learning: the 4 critics' actor targets pooled into one fit (actor_update=batched), a
# 64-unit actor and VAE, fewer greedy and VAE samples and candidates, 2 VAE steps. The critics
# keep their 256 units: runs with 64-unit critics had not learned by 2500-3000 frames.
PENDULUM = [
    "env=Pendulum-v1",
    "critics=4",
    "schedule.actor_update=batched",
    "replay_buffer.batch_size=64",
    "schedule.critic_gradient_steps=5",
    "schedule.actor_gradient_steps=10",
    "schedule.vae_gradient_steps=2",
    "loss.num_greedy_samples=25",
    "loss.num_vae_samples=5",
    "actor.num_candidates=1024",
    "network.actor_hidden=[64]",
    "network.vae_hidden=[64]",
    "loss.rho=16.9",
    "loss.alpha=0.56",
    "loss.actor_lambda=0.3",
    "loss.gamma=0.95",
    "optim.critic_lr=2.3e-3",
    "optim.actor_lr=9e-4",
    "optim.vae_lr=2.9e-4",
    "collector.init_random_frames=1000",
    "collector.total_frames=2000",
    "eval.interval=2000",
    "eval.episodes=5",
    "compile=false",
    "threads=1",
    "logger.backend=none",
    "checkpoint.interval=0",
]


def test_cbdpi_learns_pendulum_in_a_short_run_through_train(tmp_path):
    cfg = compose_config(PENDULUM)
    # the untrained actor (a uniform discriminator: random candidates) on the run's evaluation
    untrained, _ = make_actor_and_loss(cfg, make_env(cfg.env, cfg.seed))
    before = episode_means(evaluate_run_policy(cfg, untrained, cfg.eval.episodes))["return"]
    summary = train(cfg, str(tmp_path))
    assert summary["frames"] == 2000 and summary["updates"] == 1001  # from frame 1000 on
    [(_, after)] = summary["eval_returns"]
    # The untrained actor scores -1087, -1183 and -1173 on seeds 0, 1 and 2 (random policies -1100
    # to -1500); these settings reach -478, -496 and -440 at 2000 frames, 600 to 730 above it. With
    # Adam learning rates of 1e-12 (0 is refused), a broken update, seed 0 ends at -1163. -800 and
    # +300 leave about 300 on either side.
    assert after > -800 and after > before + 300, (before, after)
