"""Algorithm 1 as a plain loop over critics: the readable reference, not the training path.

Every critic gets its own unstacked Q^A / Q^B tensors and its own Adam, networks are evaluated on
concatenated ``[s; a]`` inputs exactly as the paper describes them, and nothing is factorised,
batched over critics or compiled. ``tests/test_reference.py`` proves that the fast path
(``cbdpi.algo.updater.CBDPIUpdater``) produces the same parameters after one update, and
``benchmarks/update_step.py`` times both. It covers the default options (dueling critics with
one hidden layer, stabilisation, ``greedy_q=min``, sequential actor, clipped Eq. 5 targets).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from cbdpi.algo.loss import CBDPILoss


def critic_tensors(slot, i: int) -> dict[str, torch.Tensor]:
    """Critic i's Q-network from one stacked slot, as plain leaf tensors with an unsplit first layer."""
    adv, val = slot.advantage, slot.value
    tensors = {
        "w1": torch.cat([adv.w_state[i], adv.w_input[i]], 0),
        "b1": adv.b_first[i, 0],
        "w2": adv.rest.weights[0][i],
        "b2": adv.rest.biases[0][i, 0],
        "v1": val.weights[0][i],
        "vb1": val.biases[0][i, 0],
        "v2": val.weights[1][i],
        "vb2": val.biases[1][i, 0],
    }
    return {k: v.detach().clone().requires_grad_() for k, v in tensors.items()}


def actor_tensors(network) -> dict[str, torch.Tensor]:
    m = network.net
    tensors = {
        "w1": torch.cat([m.w_state[0], m.w_input[0]], 0),
        "b1": m.b_first[0, 0],
        "w2": m.rest.weights[0][0],
        "b2": m.rest.biases[0][0, 0],
    }
    return {k: v.detach().clone().requires_grad_() for k, v in tensors.items()}


def q_value(p, s, a, rho):
    """Paper 3.2.2: ``Q(s, a) = V(s) - rho * sigmoid(Ã([s; a]))``; ``s`` broadcasts against ``a``."""
    s_full = s.expand(*a.shape[:-1], s.shape[-1])
    adv = torch.relu(torch.cat([s_full, a], -1) @ p["w1"] + p["b1"]) @ p["w2"] + p["b2"]
    value = torch.relu(s @ p["v1"] + p["vb1"]) @ p["v2"] + p["vb2"]
    return (value - rho * torch.sigmoid(adv)).squeeze(-1)


def acceptance(p, s, a):
    """Paper 3.3.2: ``pi(s, a) = sigmoid(MLP([s; a]))``."""
    s_full = s.expand(*a.shape[:-1], s.shape[-1])
    return torch.sigmoid(torch.relu(torch.cat([s_full, a], -1) @ p["w1"] + p["b1"]) @ p["w2"] + p["b2"]).squeeze(-1)


def reference_update(loss: CBDPILoss, batch: TensorDictBase, noise: dict, steps: int = 10, lr: float = 1e-4):
    """One pass of Algorithm 1 on a ``[Nc, N]`` batch with the random draws of ``noise``
    (``cbdpi.algo.loss.draw_noise``). Trains ``loss.vae`` in place; returns ``(a_slot, critics, actor,
    eq4_targets)``: the new Q^A slot index, each critic's trained Q^A tensors, the trained actor
    tensors, and the Eq. 4 targets of the executed actions (``[Nc, N]``)."""
    rho, alpha, gamma, lam = loss.critics.q_a.rho, loss.alpha, loss.gamma, loss.actor_lambda
    obs, act = batch["observation"], batch["action"]
    reward, next_obs = batch["next", "reward"][..., 0], batch["next", "observation"]
    terminated = batch["next", "terminated"][..., 0]
    num_critics, n = obs.shape[:2]
    # the shared VAE, on critic 0's batch (Eq. 3)
    vae_optim = torch.optim.Adam(loss.vae.parameters(), lr=lr)
    for _ in range(steps):
        vae_optim.zero_grad()
        loss.vae.loss(obs[0], act[0], noise["vae_eps"])[0].backward()
        vae_optim.step()
    a_slot = 1 - int(loss.critics.a_slot)  # "swap Q^A and Q^B"
    critics, greedy, eq4_targets = [], [], []
    for i in range(num_critics):
        q_a = critic_tensors(loss.critics.slots[a_slot], i)
        q_b = critic_tensors(loss.critics.slots[1 - a_slot], i)
        with torch.no_grad():
            # Eq. 4: V(s') = max over decoder samples of min(Q^A, Q^B)
            decoded = loss.vae.decode(next_obs[i], noise["vae_z"][0, i])  # [N, K, A]
            s_next = next_obs[i].unsqueeze(1)
            v_next = torch.minimum(q_value(q_a, s_next, decoded, rho), q_value(q_b, s_next, decoded, rho)).amax(-1)
            q_exec = q_value(q_a, obs[i], act[i], rho)
            target = q_exec + alpha * (reward[i] + gamma * (~terminated[i]).float() * v_next - q_exec)
            # 3.2.1: S' = {S, S}, A' = {A, uniform}, Q' = {Eq. 4, snapshot of Q^A(S, uniform)}
            uniform = noise["stabilize_actions"][0, i]
            s2, a2 = torch.cat([obs[i], obs[i]]), torch.cat([act[i], uniform])
            q2 = torch.cat([target, q_value(q_a, obs[i], uniform, rho)])
            eq4_targets.append(target)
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
    return a_slot, critics, actor, torch.stack(eq4_targets)
