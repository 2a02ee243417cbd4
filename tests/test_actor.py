"""The discriminator actor: uniform when untrained, concentrated after training, TorchRL policy."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Bounded
from torchrl.envs import GymEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cbdpi.algo.actor import DiscriminatorActor, DiscriminatorNetwork
from cbdpi.algo.fit import OptimizerFit
from cbdpi.algo.loss import actor_mse
from conftest import make_loss


def _spec(low, high):
    return Bounded(low=torch.tensor(low), high=torch.tensor(high), shape=(len(low),))


def _ks_uniform(samples, low, high):
    """Kolmogorov-Smirnov distance of 1-d samples to U(low, high)."""
    x = ((samples - low) / (high - low)).sort().values
    n = x.numel()
    cdf = torch.arange(1, n + 1) / n
    return torch.maximum((cdf - x).abs(), (x - (cdf - 1 / n)).abs()).max().item()


@pytest.mark.slow
def test_untrained_actor_is_uniform_over_the_box():
    spec = _spec([-1.0, 0.0, -2.0], [1.0, 3.0, -1.0])
    actor = DiscriminatorActor(DiscriminatorNetwork(5, 3), spec, num_candidates=256)
    td = TensorDict({"observation": torch.randn(4000, 5)}, [4000])
    with set_exploration_type(ExplorationType.RANDOM):
        actions = actor(td)["action"]
    assert actions.shape == (4000, 3)
    for d, (lo, hi) in enumerate([(-1, 1), (0, 3), (-2, -1)]):
        # KS critical value at 1% for n = 4000 is 1.63 / sqrt(n) = 0.026
        assert _ks_uniform(actions[:, d], lo, hi) < 0.026, d
    # and dimensions are not correlated
    corr = torch.corrcoef(actions.T)
    assert (corr - torch.eye(3)).abs().max() < 0.06


def test_trained_actor_concentrates_on_the_greedy_action():
    loss = make_loss(obs_dim=2, action_dim=2, hidden=(32,), actor_lambda=0.1)
    actor = DiscriminatorActor(loss.actor_network, _spec([-1.0, -1.0], [1.0, 1.0]), num_candidates=512)
    obs = torch.randn(128, 2)
    greedy = torch.tensor([0.5, -0.5]).expand(128, 2)
    fit = OptimizerFit(loss.actor_network, actor_mse, lr=3e-3)
    for _ in range(300):  # Eq. 5 targets rebuilt from the current pi each time, as in training
        actions, targets = loss.actor_targets(obs, greedy, loss.action_box.sample(128))
        fit(obs, actions, targets, steps=1)
    with set_exploration_type(ExplorationType.RANDOM):
        sampled = actor(TensorDict({"observation": obs}, [128]))["action"]
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        best = actor(TensorDict({"observation": obs}, [128]))["action"]
    # uniform actions are on average ~0.9 from (0.5, -0.5); sampled ones must be much closer
    uniform = loss.action_box.sample(128)
    assert (sampled - greedy).norm(dim=-1).mean() < 0.45 < (uniform - greedy).norm(dim=-1).mean()
    with torch.no_grad():
        pi_greedy = loss.actor_network(obs, greedy[:, None])[:, 0]
        pi_uniform = loss.actor_network(obs, uniform[:, None])[:, 0]
        pi_best = loss.actor_network(obs, best[:, None])[:, 0]
    assert pi_greedy.mean() > 0.9 and pi_uniform.mean() < 0.3  # Eq. 5 pushed P+ up, P- down
    # deterministic mode: a candidate at least as probable as the greedy action itself
    assert (pi_best >= pi_greedy - 0.05).float().mean() > 0.95


def test_deterministic_mode_takes_the_most_probable_candidate_and_batches():
    net = DiscriminatorNetwork(3, 1, [8], zero_init_output=False)
    actor = DiscriminatorActor(net, _spec([-1.0], [1.0]), num_candidates=64)
    obs = torch.randn(2, 3, 3)  # any batch shape
    torch.manual_seed(1)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        action = actor(TensorDict({"observation": obs}, [2, 3]))["action"]
    assert action.shape == (2, 3, 1)
    torch.manual_seed(1)
    candidates = actor.action_box.sample(6, 64)
    probs = net(obs.reshape(6, 3), candidates)
    expected = candidates[torch.arange(6), probs.argmax(-1)]
    torch.testing.assert_close(action.reshape(6, 1), expected)


def test_rejecting_every_candidate_falls_back_per_setting():
    for on_reject in ("proportional", "best", "uniform"):
        net = DiscriminatorNetwork(2, 2, [8])
        with torch.no_grad():
            net.net.output_layer[1].fill_(-60.0)  # pi ~ 1e-26: nothing is ever accepted
        actor = DiscriminatorActor(net, _spec([-1.0, -1.0], [1.0, 1.0]), num_candidates=32, on_reject=on_reject)
        action = actor(TensorDict({"observation": torch.randn(500, 2)}, [500]))["action"]
        assert torch.isfinite(action).all() and (action.abs() <= 1).all()
        assert action.std(0).min() > 0.4  # equal pi everywhere: still spread over the box


class _TinyLinearPi(torch.nn.Module):
    """pi(s, a) = 1e-20 (a_0 + 1) / 2: no candidate is ever accepted, and pi still varies."""

    hidden_width = 1

    def forward(self, obs, actions):
        return 1e-20 * (actions[..., 0] + 1) / 2


@pytest.mark.parametrize(
    "on_reject, mean_a0",
    [
        ("best", 1.0 - 1 / 257),  # the largest of 256 uniform a_0: E = 1 - 2/(K+1)
        ("uniform", 0.0),  # the first candidate: uniform a_0
        ("proportional", 1 / 3),  # a_0 with density (a_0 + 1)/2 on [-1, 1] as K grows: E = 1/3
    ],
)
def test_each_fallback_picks_the_candidate_its_name_says(on_reject, mean_a0):
    torch.manual_seed(0)
    actor = DiscriminatorActor(
        _TinyLinearPi(), _spec([-1.0, -1.0], [1.0, 1.0]), num_candidates=256, on_reject=on_reject
    )
    a0 = actor(TensorDict({"observation": torch.randn(4000, 2)}, [4000]))["action"][:, 0]
    # standard errors: 0.0001 (best), 0.009 (uniform), 0.0075 (proportional); the values 0.05 apart
    assert abs(a0.mean().item() - mean_a0) < 0.03, (on_reject, a0.mean().item())


@pytest.mark.slow
def test_collector_runs_the_actor_on_bipedal_walker():
    env = GymEnv("BipedalWalker-v3")
    actor = DiscriminatorActor(DiscriminatorNetwork(24, 4), env.action_spec, num_candidates=128)
    collector = Collector(env, actor, frames_per_batch=20, total_frames=40)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2
    action = torch.cat([b["action"] for b in batches])
    assert action.shape == (40, 4) and (action.abs() <= 1).all() and action.std() > 0.3


def test_vae_actor_ablation_imitates_the_greedy_actions():
    """actor.kind=vae (4.3): the actor is a conditional VAE fit on (s, A*) by the updater."""
    from cbdpi.algo.actor import VAEActor
    from cbdpi.algo.box import ActionBox
    from cbdpi.algo.critics import CriticEnsemble
    from cbdpi.algo.loss import CBDPILoss
    from cbdpi.algo.updater import CBDPIUpdater
    from cbdpi.algo.vae import ConditionalVAE

    spec = _spec([-1.0, -1.0], [1.0, 1.0])
    box = ActionBox(spec.space.low, spec.space.high)
    actor_vae = ConditionalVAE(3, box, [64], latent_dim=2)
    critics, vae = CriticEnsemble(2, 3, 2, [16], 4.0), ConditionalVAE(3, box, [16], latent_dim=2)
    loss = CBDPILoss(actor_vae, critics, vae, box, actor_kind="vae")
    updater = CBDPIUpdater(loss, batch_size=64, actor_gradient_steps=400, actor_lr=3e-3)
    actor = VAEActor(actor_vae, spec)
    obs = torch.randn(256, 3)
    greedy = torch.stack([0.8 * torch.tanh(obs[:, 0]), -0.5 * torch.ones(256)], -1)  # A* depends on s
    updater._fit_actor(obs, greedy, None)
    td = TensorDict({"observation": obs}, [256])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        first = actor(td.clone())["action"]
        assert torch.equal(first, actor(td.clone())["action"])
    assert (first - greedy).abs().mean() < 0.1  # the mode sits on the state's greedy action
    with set_exploration_type(ExplorationType.RANDOM):
        sampled = actor(td.clone())["action"]
    assert ((sampled >= -1) & (sampled <= 1)).all() and not torch.equal(sampled, first)
    assert (sampled - greedy).abs().mean() < 0.3
    loss_td = loss(
        TensorDict(
            {
                "observation": obs[:64],
                "action": greedy[:64],
                "next": {
                    "observation": obs[:64],
                    "reward": torch.zeros(64, 1),
                    "terminated": torch.zeros(64, 1, dtype=torch.bool),
                },
            },
            [64],
        )
    )
    assert torch.isfinite(loss_td["loss_actor"])


def test_chunked_acting_equals_one_network_call(monkeypatch):
    """Large batches are evaluated a few observations at a time (bounded memory); the actions are
    exactly those of one call on the whole batch, stochastic (accepted and fallback rows) and
    deterministic."""
    import cbdpi.algo.actor as actor_module

    net = DiscriminatorNetwork(3, 2, [16], zero_init_output=False)
    with torch.no_grad():
        net.net.output_layer[1].fill_(-4.0)  # pi ~ 0.02: some rows accept none of 64 candidates
    actor = DiscriminatorActor(net, _spec([-1.0, -2.0], [1.0, 0.5]), num_candidates=64)
    obs = torch.randn(5, 13, 3)  # any batch shape: 65 observations
    rows_per_call = []
    forward = net.forward
    monkeypatch.setattr(net, "forward", lambda o, a: rows_per_call.append(o.shape[0]) or forward(o, a))

    def act(mode, max_elements):
        monkeypatch.setattr(actor_module, "MAX_CHUNK_ELEMENTS", max_elements)
        rows_per_call.clear()
        torch.manual_seed(3)
        with set_exploration_type(mode):
            action = actor(TensorDict({"observation": obs}, [5, 13]))["action"]
        return action, list(rows_per_call), torch.rand(1)  # and the generator's state after

    for mode in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        whole, whole_calls, after_whole = act(mode, 2**40)
        chunked, chunked_calls, after_chunked = act(mode, 7 * 64 * 16)  # 7 observations per call
        one_by_one, single_calls, after_single = act(mode, 1)
        assert whole_calls == [65] and chunked_calls == [7] * 9 + [2] and single_calls == [1] * 65
        assert whole.shape == (5, 13, 2)
        assert torch.equal(whole, chunked) and torch.equal(whole, one_by_one), mode
        assert torch.equal(after_whole, after_chunked) and torch.equal(after_whole, after_single)
    # the fallback really ran: rows where no candidate was accepted exist in this set-up
    torch.manual_seed(3)
    candidates = actor.action_box.sample(65, 64)
    probs = net(obs.reshape(65, 3), candidates)
    accepted = (torch.rand_like(probs) < probs).any(-1)
    assert 0 < int(accepted.sum()) < 65


def test_acting_on_many_observations_stays_within_the_chunk_size(monkeypatch):
    from cbdpi.algo.actor import MAX_CHUNK_ELEMENTS

    net = DiscriminatorNetwork(24, 4, [256])
    actor = DiscriminatorActor(net, _spec([-1.0] * 4, [1.0] * 4), num_candidates=4096)
    rows_per_call = []
    forward = net.forward
    monkeypatch.setattr(net, "forward", lambda o, a: rows_per_call.append(o.shape[0]) or forward(o, a))
    action = actor(TensorDict({"observation": torch.randn(20, 24)}, [20]))["action"]
    assert action.shape == (20, 4) and sum(rows_per_call) == 20 and len(rows_per_call) > 1
    assert max(rows_per_call) * 4096 * 256 <= MAX_CHUNK_ELEMENTS
