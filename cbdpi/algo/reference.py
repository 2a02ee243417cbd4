"""Algorithm 1 as a plain loop over critics: the readable reference, not the training path.

Every critic gets its own unstacked Q^A / Q^B tensors and its own Adam, every network (critics,
actor, the VAE's encoder and decoder) is evaluated on concatenated ``[s; x]`` inputs exactly as
the paper describes them, and nothing is factorised, batched over critics or compiled; only the
parameters are read from the fast path's modules. ``tests/test_reference.py`` proves that the fast path
(``cbdpi.algo.updater.CBDPIUpdater``) produces the same parameters after one update, and
``benchmarks/update_step.py`` times both. It covers the default options (dueling critics with
one hidden layer, stabilisation, ``greedy_q=min``, sequential actor, clipped Eq. 5 targets).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase

from cbdpi.algo.loss import CBDPILoss
from cbdpi.algo.vae import LOG_VAR_MAX, LOG_VAR_MIN


def random_batch(
    num_critics: int, batch_size: int, obs_dim: int, action_dim: int, terminated: float = 0.3, device="cpu"
) -> TensorDict:
    """A batch of made-up transitions in the layout ``CBDPIUpdater.update`` reads, ``[Nc, N]``:
    Gaussian observations and rewards, actions uniform in [-1, 1], a share ``terminated`` of
    terminal next states. What the reference tests and the update benchmarks feed both paths."""
    nc, n = num_critics, batch_size
    return TensorDict(
        {
            "observation": torch.randn(nc, n, obs_dim),
            "action": torch.rand(nc, n, action_dim) * 2 - 1,
            "next": {
                "observation": torch.randn(nc, n, obs_dim),
                "reward": torch.randn(nc, n, 1),
                "terminated": torch.rand(nc, n, 1) < terminated,
            },
        },
        [nc, n],
    ).to(device)


def _mlp_tensors(net, i: int) -> dict[str, torch.Tensor]:
    """Member i of a one-hidden-layer ``StackedStateInputMLP`` with its first layer unsplit."""
    return {
        "w1": torch.cat([net.w_state[i], net.w_input[i]], 0),
        "b1": net.b_first[i, 0],
        "w2": net.rest.weights[0][i],
        "b2": net.rest.biases[0][i, 0],
    }


def _leaves(tensors: dict) -> dict:
    return {k: _leaves(v) if isinstance(v, dict) else v.detach().clone().requires_grad_() for k, v in tensors.items()}


def _all(tensors: dict) -> list[torch.Tensor]:
    return [t for v in tensors.values() for t in (_all(v) if isinstance(v, dict) else [v])]


def critic_tensors(slot, i: int) -> dict[str, torch.Tensor]:
    """Critic i's Q-network from one stacked slot, as plain leaf tensors with an unsplit first layer."""
    val = slot.value
    tensors = {
        **_mlp_tensors(slot.advantage, i),
        "v1": val.weights[0][i],
        "vb1": val.biases[0][i, 0],
        "v2": val.weights[1][i],
        "vb2": val.biases[1][i, 0],
    }
    return _leaves(tensors)


def actor_tensors(network) -> dict[str, torch.Tensor]:
    return _leaves(_mlp_tensors(network.net, 0))


def vae_tensors(vae) -> dict[str, dict[str, torch.Tensor]]:
    """The shared VAE's encoder and decoder, as plain leaf tensors with unsplit first layers."""
    return _leaves({"encoder": _mlp_tensors(vae.encoder, 0), "decoder": _mlp_tensors(vae.decoder, 0)})


def mlp(p, s, x):
    """One hidden layer on the concatenation ``[s; x]``; ``s`` broadcasts against ``x``."""
    s_full = s.expand(*x.shape[:-1], s.shape[-1])
    return torch.relu(torch.cat([s_full, x], -1) @ p["w1"] + p["b1"]) @ p["w2"] + p["b2"]


def q_value(p, s, a, rho):
    """Paper 3.2.2: ``Q(s, a) = V(s) - rho * sigmoid(Ã([s; a]))``; ``s`` broadcasts against ``a``."""
    value = torch.relu(s @ p["v1"] + p["vb1"]) @ p["v2"] + p["vb2"]
    return (value - rho * torch.sigmoid(mlp(p, s, a))).squeeze(-1)


def acceptance(p, s, a):
    """Paper 3.3.2: ``pi(s, a) = sigmoid(MLP([s; a]))``."""
    return torch.sigmoid(mlp(p, s, a)).squeeze(-1)


def vae_loss(p, s, a, eps, kl_weight):
    """Eq. 3 with BCQ's reductions (both terms averaged over their elements), z = mu + sigma eps."""
    mu, log_var = mlp(p["encoder"], s, a).chunk(2, -1)
    log_var = log_var.clamp(LOG_VAR_MIN, LOG_VAR_MAX)
    z = mu + torch.exp(0.5 * log_var) * eps
    recon = ((mlp(p["decoder"], s, z) - a) ** 2).mean()
    kl = (-0.5 * (1 + log_var - mu**2 - log_var.exp())).mean()
    return recon + kl_weight * kl


def vae_decode(p, s, z, low, high):
    """D(s, z), clipped to the action box; ``s: [N, O]``, ``z: [N, K, latent]`` -> ``[N, K, A]``."""
    return torch.clamp(mlp(p["decoder"], s.unsqueeze(1), z), low, high)


@dataclass
class ReferenceResult:
    a_slot: int  # the new Q^A slot index
    critics: list[dict[str, torch.Tensor]]  # each critic's trained Q^A
    actor: dict[str, torch.Tensor]
    vae: dict[str, dict[str, torch.Tensor]]
    critic_targets: torch.Tensor  # [Nc, N, 2]: Eq. 4 on the executed actions, Q^A's snapshot on the uniform ones


def reference_update(
    loss: CBDPILoss, batch: TensorDictBase, noise: dict, steps: int = 10, lr: float = 1e-4
) -> ReferenceResult:
    """One pass of Algorithm 1 on a ``[Nc, N]`` batch with the random draws of ``noise``
    (``cbdpi.algo.loss.draw_noise``), starting from ``loss``'s parameters, which it leaves as they
    are."""
    rho, alpha, gamma, lam = loss.critics.q_a.rho, loss.alpha, loss.gamma, loss.actor_lambda
    obs, act = batch["observation"], batch["action"]
    reward, next_obs = batch["next", "reward"][..., 0], batch["next", "observation"]
    terminated = batch["next", "terminated"][..., 0]
    num_critics, n = obs.shape[:2]
    low, high = loss.action_box.low, loss.action_box.high
    # the shared VAE, on critic 0's batch (Eq. 3)
    vae = vae_tensors(loss.vae)
    vae_optim = torch.optim.Adam(_all(vae), lr=lr)
    for _ in range(steps):
        vae_optim.zero_grad()
        vae_loss(vae, obs[0], act[0], noise["vae_eps"], loss.vae.kl_weight).backward()
        vae_optim.step()
    a_slot = 1 - int(loss.critics.a_slot)  # "swap Q^A and Q^B"
    critics, greedy, critic_targets = [], [], []
    for i in range(num_critics):
        q_a = critic_tensors(loss.critics.slots[a_slot], i)
        q_b = critic_tensors(loss.critics.slots[1 - a_slot], i)
        with torch.no_grad():
            # Eq. 4: V(s') = max over decoder samples of min(Q^A, Q^B)
            decoded = vae_decode(vae, next_obs[i], noise["vae_z"][0, i], low, high)  # [N, K, A]
            s_next = next_obs[i].unsqueeze(1)
            v_next = torch.minimum(q_value(q_a, s_next, decoded, rho), q_value(q_b, s_next, decoded, rho)).amax(-1)
            q_exec = q_value(q_a, obs[i], act[i], rho)
            target = q_exec + alpha * (reward[i] + gamma * (~terminated[i]).float() * v_next - q_exec)
            # 3.2.1: S' = {S, S}, A' = {A, uniform}, Q' = {Eq. 4, snapshot of Q^A(S, uniform)}
            uniform = noise["stabilize_actions"][0, i]
            s2, a2 = torch.cat([obs[i], obs[i]]), torch.cat([act[i], uniform])
            q2 = torch.cat([target, q_value(q_a, obs[i], uniform, rho)])
            critic_targets.append(q2.view(2, n).T)
        optim = torch.optim.Adam(list(q_a.values()), lr=lr)
        for _ in range(steps):
            optim.zero_grad()
            ((q_value(q_a, s2, a2, rho) - q2) ** 2).mean().backward()
            optim.step()
        with torch.no_grad():
            # 3.3: the best of the uniform candidates under min(Q^A, Q^B)
            candidates = noise["greedy_candidates"][i]  # [N, K, A]
            s = obs[i].unsqueeze(1)
            scores = torch.minimum(q_value(q_a, s, candidates, rho), q_value(q_b, s, candidates, rho))
            greedy.append(candidates[torch.arange(n), scores.argmax(-1)])
        critics.append(q_a)
    actor = actor_tensors(loss.actor_network)
    actor_optim = torch.optim.Adam(list(actor.values()), lr=lr)
    for i in noise["actor_order"].tolist():
        s2 = torch.cat([obs[i], obs[i]])
        a2 = torch.cat([greedy[i], noise["counter_examples"][i]])
        with torch.no_grad():
            p = acceptance(actor, s2, a2)
            p_target = torch.cat([p[:n] + lam, p[n:] - lam]).clamp(0, 1)  # Eq. 5
        for _ in range(steps):
            actor_optim.zero_grad()
            ((acceptance(actor, s2, a2) - p_target) ** 2).mean().backward()
            actor_optim.step()
    return ReferenceResult(a_slot, critics, actor, vae, torch.stack(critic_targets))
