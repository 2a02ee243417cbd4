"""The SAC baseline (cbdpi/baselines/sac.py): its config, actor modes, bootstrapping, checkpoint state and
its NaN guard. What an update steps and whether it learns: tests/test_baselines.py, with the other peers."""

import copy

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cbdpi.baselines.sac import make_sac_actor_and_loss, make_sac_updater
from cbdpi.baselines.updater import ActorCriticUpdater
from cbdpi.builders import make_env, make_replay_buffer
from cbdpi.errors import NonFiniteLossError
from conftest import compose_config


def _compose(overrides=()):
    return compose_config(["env=Pendulum-v1", "algo=sac", "compile=false", *overrides])


@pytest.fixture(scope="module")
def cfg():
    return _compose()


@pytest.fixture(scope="module")
def transitions(cfg):
    """300 random-policy Pendulum transitions (one episode boundary inside)."""
    torch.manual_seed(0)
    env = make_env(cfg.env, 0)
    actor, _ = make_sac_actor_and_loss(cfg, env)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        return env.rollout(300, actor, break_when_any_done=False)


def _build(cfg, seed=0):
    env = make_env(cfg.env, seed)
    actor, loss = make_sac_actor_and_loss(cfg, env)
    return env, actor, loss, make_sac_updater(cfg, loss)


def _batch(cfg, transitions):
    rb = make_replay_buffer(cfg)
    rb.extend(transitions)
    return rb


def test_config_composes_sac(cfg):
    assert cfg.algo == "sac"
    assert cfg.replay_buffer.batch_size == 256 and cfg.replay_buffer.capacity == 100_000
    assert list(cfg.sac.hidden) == [256, 256]


def test_actor_random_and_deterministic_modes(cfg):
    env, actor, loss, _ = _build(cfg)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    obs = env.reset().expand(512).clone()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        actions = actor(obs.clone())["action"]
    assert actions.shape == (512, 1)
    assert (actions >= low).all() and (actions <= high).all()
    assert actions.std() > 0.1
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        first = actor(obs[:1].clone())
        second = actor(obs[:1].clone())
    assert torch.equal(first["action"], second["action"])
    # the tanh of the Gaussian mean, scaled to the box
    expected = low + (high - low) * (torch.tanh(first["loc"]) + 1) / 2
    torch.testing.assert_close(first["action"], expected)
    assert loss.target_entropy.item() == -1.0  # auto: -dim(A)


def test_batched_env_sizes_from_one_env(cfg):
    env = make_env(cfg.env, 0, num_envs=2)
    actor, loss = make_sac_actor_and_loss(cfg, env)
    assert loss.target_entropy.item() == -1.0
    with torch.no_grad():
        rollout = env.rollout(3, actor)
    assert rollout["action"].shape == (2, 3, 1)
    env.close()


def test_bootstrapping_stops_on_terminated_not_truncated(cfg):
    _, _, loss, _ = _build(cfg)
    est = loss.value_estimator
    td = TensorDict(
        {
            "next": {
                "reward": torch.ones(3, 1),
                "terminated": torch.tensor([[True], [False], [False]]),
                "truncated": torch.tensor([[False], [True], [False]]),
                "done": torch.tensor([[True], [True], [False]]),
                est.tensor_keys.value: torch.full((3, 1), 10.0),
            }
        },
        [3],
    )
    torch.testing.assert_close(est.value_estimate(td), torch.tensor([[1.0], [1.0 + 0.99 * 10], [1.0 + 0.99 * 10]]))


def test_state_dict_round_trip_reproduces_the_next_update(cfg, transitions):
    rb = _batch(cfg, transitions)
    _, _, loss_a, upd_a = _build(cfg)
    upd_a.update(upd_a.sample(rb))
    batch = upd_a.sample(rb)
    saved_loss = copy.deepcopy(loss_a.state_dict())
    saved_updater = copy.deepcopy(upd_a.state_dict())
    assert any(key.startswith("target_qvalue_network_params") for key in saved_loss)
    rng = torch.get_rng_state()
    metrics_a = upd_a.update(batch)

    torch.manual_seed(123)  # different initial weights, overwritten by the load
    _, _, loss_b, upd_b = _build(cfg)
    loss_b.load_state_dict(saved_loss)
    upd_b.load_state_dict(saved_updater)
    assert upd_b.num_updates == 1
    torch.set_rng_state(rng)
    metrics_b = upd_b.update(batch)

    for key in metrics_a.keys():
        assert torch.equal(metrics_a[key], metrics_b[key]), key
    state_a, state_b = loss_a.state_dict(), loss_b.state_dict()
    assert state_a.keys() == state_b.keys()
    for key in state_a:
        assert torch.equal(state_a[key], state_b[key]), key
    assert upd_b.num_updates == 2


def test_nan_reward_raises_naming_the_loss(cfg, transitions):
    _, _, loss, updater = _build(cfg)
    batch = updater.sample(_batch(cfg, transitions)).clone()
    batch["next", "reward"][0] = float("nan")
    before = loss.qvalue_network_params.detach().clone()
    with pytest.raises(NonFiniteLossError, match=r"loss_qvalue became nan during update 1"):
        updater.update(batch)
    assert updater.num_updates == 0
    assert (loss.qvalue_network_params.detach() == before).all()  # raised before any step


def test_updater_is_sized_from_the_config(cfg):
    _, _, loss, updater = _build(cfg)
    assert isinstance(updater, ActorCriticUpdater)
    assert updater.batch_size == 256 and updater.target_updater.eps == pytest.approx(1 - cfg.sac.tau)
    assert set(updater.optimizers) == {"actor", "critic", "alpha"}
    assert all(group["lr"] == cfg.sac.lr for opt in updater.optimizers.values() for group in opt.param_groups)
