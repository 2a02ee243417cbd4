"""Eq. 3, 4, 5, the stabilisation of 3.2.1 and the dueling bound, against hand-computed values."""

import pytest
import torch

from cbdpi.algo.loss import eq4_targets, eq5_targets
from conftest import make_loss


def _zero_(module):
    with torch.no_grad():
        for p in module.parameters():
            p.zero_()


def _constant_q(slot, value):
    """Make every critic of one slot output Q(s, a) = value - rho * sigmoid(0) = value - rho/2."""
    _zero_(slot)
    with torch.no_grad():
        slot.value.biases[-1].fill_(value)


def test_vae_loss_eq3_hand_computed():
    loss = make_loss(obs_dim=2, action_dim=2)
    vae = loss.vae
    _zero_(vae)
    with torch.no_grad():
        enc_bias = vae.encoder.rest.biases[-1]  # [1, 1, 2 * latent]: mu then log sigma^2
        enc_bias[..., :3] = 1.0  # mu = 1, log sigma^2 = 0
    obs = torch.zeros(4, 2)
    action = torch.tensor([[0.5, -0.5]]).expand(4, 2)
    out = loss.vae_loss(obs, action, eps=torch.randn(4, 3))
    # recon = mean((0 - a)^2) = 0.25; KL term = -0.5 (1 + 0 - 1 - 1) = 0.5; L = 0.25 + 0.5 * 0.5
    assert out["vae_recon"].item() == pytest.approx(0.25)
    assert out["vae_kl"].item() == pytest.approx(0.5)
    assert out["loss_vae"].item() == pytest.approx(0.5)

    # a decoder that reads z: D(s, z) = (relu(z_0), 0), and sigma = 2 (log sigma^2 = log 4), so
    # the reparameterised z_0 = mu + sigma eps_0 = 1 + 2 eps_0 reaches the reconstruction
    with torch.no_grad():
        enc_bias[..., 3:] = torch.log(torch.tensor(4.0))
        vae.decoder.w_input[0, 0, 0] = 1.0
        vae.decoder.rest.weights[-1][0, 0, 0] = 1.0
    eps = torch.tensor([[0.5, 0.0, 0.0], [1.0, 2.0, 0.0], [0.25, 0.0, -1.0], [2.0, 0.0, 0.0]])
    out = loss.vae_loss(obs, action, eps=eps)
    z0 = 1.0 + 2.0 * eps[:, 0]  # 2, 3, 1.5, 5: all positive, so relu(z_0) = z_0
    # recon: mean over the 4 x 2 entries of (z_0 - 0.5)^2 and (0 + 0.5)^2
    recon = (((z0 - 0.5) ** 2).sum() + 4 * 0.25) / 8
    # KL per latent dim: -0.5 (1 + log 4 - 1 - 4) = 2 - 0.5 log 4
    kl = 2.0 - 0.5 * torch.log(torch.tensor(4.0))
    assert out["vae_recon"].item() == pytest.approx(recon.item())
    assert out["vae_kl"].item() == pytest.approx(kl.item())
    assert out["loss_vae"].item() == pytest.approx(recon.item() + 0.5 * kl.item())


def test_eq4_targets_and_stabilisation_hand_computed():
    loss = make_loss(num_critics=2, obs_dim=3, action_dim=1, rho=4.0, alpha=0.1, gamma=0.9)
    # Q^A(s, a) = 3 - 4 sigmoid(relu(a)): depends on the action, so the executed and the uniform
    # halves of A' get different targets; Q^B(s, a) = 1 - 4 sigmoid(0) = -1 everywhere
    _constant_q(loss.critics.q_a, 3.0)
    with torch.no_grad():
        loss.critics.q_a.advantage.w_input[:, 0, 0] = 1.0
        loss.critics.q_a.advantage.rest.weights[-1][:, 0, 0] = 1.0
    _constant_q(loss.critics.q_b, 1.0)
    _zero_(loss.vae.decoder)  # every decoded a' = 0, where Q^A(s', 0) = 3 - 2 = 1 > Q^B = -1
    nc, n = 2, 3
    obs = torch.randn(nc, n, 3)
    action = torch.rand(nc, n, 1)  # in [0, 1): relu(a) = a
    uniform = torch.rand(nc, n, 1)
    reward = torch.full((nc, n), 2.0)
    terminated = torch.tensor([[False, True, False], [False, False, True]])
    z = torch.randn(nc, n, 5, 3)
    actions, targets = loss.critic_targets(obs, action, reward, torch.randn(nc, n, 3), terminated, z, uniform)
    # V(s') = max_a' min(Q^A, Q^B)(s', a') = min(1, -1) = -1 (Q^A alone would give 1);
    # target = Q^A(s, a) + 0.1 (2 + 0.9 V(s') [0 if terminal] - Q^A(s, a))
    q_executed = 3.0 - 4.0 * torch.sigmoid(action[..., 0])
    expected = q_executed + 0.1 * (2.0 + torch.where(terminated, 0.0, 0.9 * -1.0) - q_executed)
    torch.testing.assert_close(targets[..., 0], expected)
    # 3.2.1: the second half fits Q^A's own snapshot on the uniform actions
    torch.testing.assert_close(targets[..., 1], 3.0 - 4.0 * torch.sigmoid(uniform[..., 0]))
    torch.testing.assert_close(actions[:, :, 0], action)
    torch.testing.assert_close(actions[:, :, 1], uniform)
    # the ablation without stabilisation keeps only the executed actions
    loss.stabilize = False
    actions, targets = loss.critic_targets(obs, action, reward, torch.randn(nc, n, 3), terminated, z, uniform)
    assert actions.shape == (nc, n, 1, 1) and targets.shape == (nc, n, 1)
    torch.testing.assert_close(targets[..., 0], expected)


def test_eq4_and_eq5_arithmetic_on_numbers():
    q, reward, v_next = torch.tensor([1.0, 1.0]), torch.tensor([2.0, 2.0]), torch.tensor([3.0, 3.0])
    terminated = torch.tensor([False, True])
    # 1 + 0.5 (2 + 0.9 * 3 - 1) = 2.85; terminal: 1 + 0.5 (2 - 1) = 1.5
    torch.testing.assert_close(
        eq4_targets(q, reward, v_next, terminated, alpha=0.5, gamma=0.9), torch.tensor([2.85, 1.5])
    )
    probs = torch.tensor([[0.95, 0.05], [0.5, 0.5]])
    torch.testing.assert_close(eq5_targets(probs, 0.1, clip=True), torch.tensor([[1.0, 0.0], [0.6, 0.4]]))
    torch.testing.assert_close(eq5_targets(probs, 0.1, clip=False), torch.tensor([[1.05, -0.05], [0.6, 0.4]]))


def test_next_state_value_is_max_over_decoded_samples_of_min_q(monkeypatch):
    loss = make_loss(num_critics=2, obs_dim=3, action_dim=2)
    next_obs = torch.randn(2, 4, 3)
    z = torch.randn(2, 4, 6, 3)
    value = loss.next_state_value(next_obs, z)
    for i in range(2):
        for b in range(4):
            best = -float("inf")
            for k in range(6):
                a = loss.vae.decode(next_obs[i, b][None], z[i, b, k][None, None])[0, 0]
                q_a = loss.critics.q_a(next_obs[:, b : b + 1], a.expand(2, 1, 1, 2))[i, 0, 0]
                q_b = loss.critics.q_b(next_obs[:, b : b + 1], a.expand(2, 1, 1, 2))[i, 0, 0]
                best = max(best, min(q_a.item(), q_b.item()))
            assert value[i, b].item() == pytest.approx(best, abs=1e-5)
    # the eager path evaluates the samples in chunks and merges their maxima: same values
    monkeypatch.setattr("cbdpi.algo.candidates.EAGER_CHUNK_ELEMENTS", 1)
    torch.testing.assert_close(loss.next_state_value(next_obs, z), value)


def test_eq5_actor_targets_hand_computed():
    loss = make_loss(actor_lambda=0.1)
    obs = torch.randn(4, 5)
    greedy, counter = torch.rand(4, 2), torch.rand(4, 2)
    actions, targets = loss.actor_targets(obs, greedy, counter)
    # untrained pi is exactly 0.5: P+ = 0.5 + 0.1, P- = 0.5 - 0.1
    torch.testing.assert_close(targets, torch.tensor([[0.6, 0.4]]).expand(4, 2))
    torch.testing.assert_close(actions[:, 0], greedy)
    torch.testing.assert_close(actions[:, 1], counter)
    loss.actor_lambda = 0.7
    _, targets = loss.actor_targets(obs, greedy, counter)
    torch.testing.assert_close(targets, torch.tensor([[1.0, 0.0]]).expand(4, 2))  # clipped to [0, 1]
    loss.clip_actor_targets = False
    _, targets = loss.actor_targets(obs, greedy, counter)
    torch.testing.assert_close(targets, torch.tensor([[1.2, -0.2]]).expand(4, 2))


def test_greedy_actions_pick_best_uniform_candidate():
    loss = make_loss(num_critics=2, obs_dim=3, action_dim=2, greedy_q="min")
    obs = torch.randn(2, 4, 3)
    candidates = torch.rand(2, 4, 7, 2) * 2 - 1
    greedy, _ = loss.greedy_actions_and_spread(obs, candidates)
    q = torch.minimum(loss.critics.q_a(obs, candidates), loss.critics.q_b(obs, candidates))
    best = candidates.gather(2, q.argmax(-1)[..., None, None].expand(2, 4, 1, 2)).squeeze(2)
    torch.testing.assert_close(greedy, best)
    loss.greedy_q = "q_a"
    q = loss.critics.q_a(obs, candidates)
    best = candidates.gather(2, q.argmax(-1)[..., None, None].expand(2, 4, 1, 2)).squeeze(2)
    torch.testing.assert_close(loss.greedy_actions_and_spread(obs, candidates)[0], best)


def test_q_spread_is_max_minus_min_over_candidates(monkeypatch):
    # one chunk, then chunks of one candidate (the eager path combines chunk results)
    loss = make_loss(num_critics=2, obs_dim=3, action_dim=2, greedy_q="min")
    obs = torch.randn(2, 4, 3)
    candidates = torch.rand(2, 4, 7, 2) * 2 - 1
    q = torch.minimum(loss.critics.q_a(obs, candidates), loss.critics.q_b(obs, candidates))
    greedy, spread = loss.greedy_actions_and_spread(obs, candidates)
    torch.testing.assert_close(spread, q.max(-1).values - q.min(-1).values)
    monkeypatch.setattr("cbdpi.algo.candidates.EAGER_CHUNK_ELEMENTS", 1)
    chunked_greedy, chunked_spread = loss.greedy_actions_and_spread(obs, candidates)
    torch.testing.assert_close(chunked_greedy, greedy)
    torch.testing.assert_close(chunked_spread, spread)
    # under Q^A alone the dueling head bounds the spread by rho (3.2.2)
    loss.greedy_q = "q_a"
    _, spread = loss.greedy_actions_and_spread(obs, candidates)
    q = loss.critics.q_a(obs, candidates)
    torch.testing.assert_close(spread, q.max(-1).values - q.min(-1).values)
    assert bool((spread > 0).all()) and bool((spread < loss.critics.q_a.rho).all())


def test_dueling_bound():
    loss = make_loss(num_critics=4, obs_dim=6, action_dim=3, rho=2.5)
    q_net = loss.critics.q_a
    obs = torch.randn(4, 32, 6) * 3
    actions = torch.rand(4, 32, 9, 3) * 2 - 1
    with torch.no_grad():
        for p in q_net.parameters():
            p.mul_(5)  # push the sigmoid towards both ends
        q = q_net(obs, actions)
        v = q_net.value(obs)[..., 0].unsqueeze(-1)
    assert (q <= v + 1e-6).all() and (q >= v - 2.5 - 1e-6).all()
    assert (q < v - 0.1).any() and (q > v - 2.4).any()  # both ends of the range are used


def test_critics_differ_at_init_and_swap():
    loss = make_loss(num_critics=3)
    critics = loss.critics
    for slot in critics.slots:
        w = slot.advantage.w_state
        assert not torch.allclose(w[0], w[1]) and not torch.allclose(w[1], w[2])
    assert not torch.allclose(critics.slots[0].advantage.w_state, critics.slots[1].advantage.w_state)
    q_a, q_b = critics.q_a, critics.q_b
    critics.swap()
    assert critics.q_a is q_b and critics.q_b is q_a and int(critics.a_slot) == 1
    obs, actions = torch.randn(3, 5, 5), torch.rand(3, 5, 4, 2)
    q = critics.q_a(obs, actions)
    assert not torch.allclose(q[0], q[1])  # critics disagree: bootstrapped diversity


def test_factorised_first_layer_equals_concatenation():
    loss = make_loss(num_critics=2, obs_dim=4, action_dim=3, hidden=(8, 6))
    adv = loss.critics.q_a.advantage
    obs, actions = torch.randn(2, 5, 4), torch.rand(2, 5, 7, 3)
    fast = adv(obs, actions)
    w_first = torch.cat([adv.w_state, adv.w_input], dim=1)  # the concatenating layer
    x = torch.cat([obs.unsqueeze(2).expand(2, 5, 7, 4), actions], -1).reshape(2, 35, 7)
    slow = adv.rest(torch.relu(torch.baddbmm(adv.b_first, x, w_first))).view(2, 5, 7, 1)
    torch.testing.assert_close(fast, slow)
