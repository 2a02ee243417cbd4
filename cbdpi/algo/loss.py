"""``CBDPILoss``: the critic ensemble, the shared VAE and every equation of Continuous BDPI.

All critic quantities are batched over the ``Nc`` critics: tensors are ``[Nc, N, ...]``, one batch
of ``N`` experiences per critic (Algorithm 1). The methods are the pieces Algorithm 1
(``cbdpi.algo.updater``, the one place that runs it) strings together; ``forward`` evaluates every
loss term once on a batch, the TorchRL way, as diagnostics.

Equations (paper numbering):
    Eq. 3   ``vae_loss``             L = L_recon + 1/2 L_KL
    Eq. 4   ``eq4_targets``          Q = Q^A + alpha (r + gamma V(s') - Q^A),
            ``next_state_value``     V(s') = max over VAE samples a' of min_l Q^l(s', a')
    3.2.1   ``critic_targets``       S' = {S, S}, A' = {A, uniform}, Q' = {Eq. 4, Q^A(S, uniform)}
    3.3     ``greedy_actions_and_spread``  best of uniform actions under Q^A or min(Q^A, Q^B)
    Eq. 5   ``eq5_targets``          P+ += lambda on greedy actions, P- -= lambda on counter-examples

The arithmetic of Eq. 4 and Eq. 5 is in functions of tensors (``eq4_targets``, ``eq5_targets``),
checkable by hand without a network; the loss module's methods feed them the networks' outputs.

What the actor is fit to is chosen at construction by ``actor_kind`` (``actor.kind``): Eq. 5 for
the discriminator, or Eq. 3 on the greedy actions for the VAE actor of the ablation of 4.3
(``ACTOR_OBJECTIVES``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from cbdpi.algo.actor import DiscriminatorNetwork
from cbdpi.algo.box import ActionBox
from cbdpi.algo.candidates import CandidateEvaluator
from cbdpi.algo.config import ActorKind, GreedyQ
from cbdpi.algo.critics import CriticEnsemble, StackedQNetwork
from cbdpi.algo.vae import ConditionalVAE


def critic_mse(q_a: StackedQNetwork, obs, actions, targets) -> torch.Tensor:
    """Sum over critics of each critic's MSE <(Q^A(S', A') - Q')^2> (Algorithm 1).

    A sum, not a mean, so that each critic's gradient is exactly that of its own MSE.
    """
    return (q_a(obs, actions) - targets).pow(2).mean(dim=(1, 2)).sum()


def actor_mse(actor_network: DiscriminatorNetwork, obs, actions, targets) -> torch.Tensor:
    """<(pi(s, a) - P'(s, a))^2> over S' x A' (Algorithm 1)."""
    return (actor_network(obs, actions) - targets).pow(2).mean()


def vae_elbo_loss(vae: ConditionalVAE, obs, action, eps) -> torch.Tensor:
    """Eq. 3 (the total only), in the ``fn(module, *data)`` form the fits take."""
    return vae.loss(obs, action, eps)[0]


def eq4_targets(q_executed, reward, v_next, terminated, alpha: float, gamma: float) -> torch.Tensor:
    """Eq. 4: Q = Q^A(s, a) + alpha (r + gamma V(s') - Q^A(s, a)); a terminal transition
    bootstraps 0 (a time limit bootstraps normally). Elementwise on matching shapes."""
    bootstrap = gamma * (~terminated).to(reward.dtype) * v_next
    return q_executed + alpha * (reward + bootstrap - q_executed)


def eq5_targets(probs: torch.Tensor, actor_lambda: float, clip: bool) -> torch.Tensor:
    """Eq. 5 on ``probs: [..., 2]`` = pi(s, A*), pi(s, Â): +lambda on the greedy action, -lambda on
    the counter-example; ``clip`` to [0, 1], the range of the sigmoid pi can reach."""
    step = torch.tensor([actor_lambda, -actor_lambda], dtype=probs.dtype, device=probs.device)
    targets = probs + step
    return targets.clamp(0.0, 1.0) if clip else targets


@dataclass(frozen=True)
class ActorObjective:
    """What the actor is fit to: ``loss_fn(actor_network, *data)`` on the data
    ``training_set(loss, obs, greedy, counter_examples)`` makes from one batch of states, their
    greedy actions A* and uniform counter-examples."""

    loss_fn: Callable[..., torch.Tensor]
    training_set: Callable[..., tuple[torch.Tensor, ...]]


def eq5_training_set(loss: CBDPILoss, obs, greedy, counter_examples) -> tuple[torch.Tensor, ...]:
    """The discriminator's data, Eq. 5: ``(obs, A' = {A*, Â}, P')``."""
    return (obs, *loss.actor_targets(obs, greedy, counter_examples))


def imitation_training_set(loss: CBDPILoss, obs, greedy, counter_examples) -> tuple[torch.Tensor, ...]:
    """The VAE actor's data, Eq. 3 on (s, A*): ``(obs, A*, eps)``; no counter-examples."""
    eps = torch.randn(obs.shape[0], loss.actor_network.latent_dim, device=obs.device)
    return obs, greedy, eps


# actor.kind -> its objective: the discriminator of 3.3.2, or the conditional VAE of 4.3's ablation
ACTOR_OBJECTIVES = {
    ActorKind.discriminator: ActorObjective(actor_mse, eq5_training_set),
    ActorKind.vae: ActorObjective(vae_elbo_loss, imitation_training_set),
}


def read_batch(batch: TensorDictBase, keys, num_critics: int, device) -> dict[str, torch.Tensor]:
    """A ``[Nc, N]`` (or ``[N]``: shared by all critics) batch read with the loss's ``keys``, on
    ``device`` (the replay buffer stores on the host)."""
    if batch.ndim == 1:
        batch = batch.expand(num_critics, *batch.shape)
    batch = batch.to(device)
    return {
        "obs": batch[keys.observation].float(),
        "action": batch[keys.action].float(),
        "reward": batch["next", keys.reward].float().reshape(batch.shape),
        "next_obs": batch["next", keys.observation].float(),
        "terminated": batch["next", keys.terminated].bool().reshape(batch.shape),
    }


class CBDPILoss(LossModule):
    """Continuous BDPI's loss module: ``Nc`` dueling critics (Q^A, Q^B each) and one shared VAE.

    Args:
        actor_network: the ``DiscriminatorNetwork`` pi(s, a), or the ``ConditionalVAE`` of
            ``actor_kind="vae"`` (its parameters are trained by the actor terms; the loss never
            owns the acting policy).
        critics: the ``CriticEnsemble``.
        vae: the shared ``ConditionalVAE``.
        action_box: bounds that uniform actions are drawn from.
        alpha: critic learning rate of Eq. 4 (paper: 0.1).
        gamma: discount (the paper does not state it; 0.99).
        actor_lambda: actor learning rate lambda of Eq. 5 (paper: 0.1).
        num_greedy_samples: uniform actions per state for the greedy step (paper: 200).
        num_vae_samples: decoder samples per next state for V(s') (paper: 50).
        greedy_q: ``"min"`` (section 3.3's equation, default) or ``"q_a"`` (Algorithm 1).
        stabilize: fit Q^A on uniform actions towards its own snapshot (3.2.1); ``False`` is the
            paper's ablation.
        clip_actor_targets: clip Eq. 5's targets to [0, 1] (pi is a sigmoid; targets outside
            can never be reached and only push its logit without bound).
        compile: ``torch.compile`` the no-grad candidate evaluations (greedy step and V(s')).
            (The training fits are compiled by the schedule, see ``cbdpi.algo.fit``.)
        actor_kind: ``"discriminator"`` (3.3.2, fit by Eq. 5) or ``"vae"`` (the ablation of 4.3:
            ``actor_network`` is a ``ConditionalVAE`` fit by Eq. 3 on the greedy actions).
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys read by the loss; rename them with ``set_keys``.

        Attributes:
            observation: the observation entry; the next one is read at ``("next", observation)``.
            action: the executed action.
            reward: read at ``("next", reward)``.
            terminated: read at ``("next", terminated)``: a terminal transition bootstraps 0.
                Truncation (time limits) bootstraps normally.
        """

        observation: str = "observation"
        action: str = "action"
        reward: str = "reward"
        terminated: str = "terminated"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_vae", "loss_critic", "loss_actor"]

    def __init__(
        self,
        actor_network: DiscriminatorNetwork | ConditionalVAE,
        critics: CriticEnsemble,
        vae: ConditionalVAE,
        action_box: ActionBox,
        *,
        alpha: float = 0.1,
        gamma: float = 0.99,
        actor_lambda: float = 0.1,
        num_greedy_samples: int = 200,
        num_vae_samples: int = 50,
        greedy_q: str = "min",
        stabilize: bool = True,
        clip_actor_targets: bool = True,
        compile: bool = False,
        actor_kind: str = "discriminator",
    ):
        super().__init__()
        greedy_q = GreedyQ(greedy_q).value  # a ValueError naming the allowed values
        self.actor_kind = ActorKind(actor_kind).value
        self.actor_objective = ACTOR_OBJECTIVES[self.actor_kind]
        self.actor_network = actor_network
        self.critics = critics
        self.vae = vae
        self.action_box = action_box
        self.alpha = alpha
        self.gamma = gamma
        self.actor_lambda = actor_lambda
        self.num_greedy_samples = num_greedy_samples
        self.num_vae_samples = num_vae_samples
        self.greedy_q = greedy_q
        self.stabilize = stabilize
        self.clip_actor_targets = clip_actor_targets
        self.compiled = compile
        single_layer = [critics.q_a.advantage, vae.decoder]
        self.fused = compile and all(net.single_hidden_layer for net in single_layer)
        self.candidates = CandidateEvaluator(self.fused, hidden=critics.q_a.advantage.w_state.shape[-1])
        self._set_in_keys()

    def _set_in_keys(self):
        keys = self.tensor_keys
        self._in_keys = [
            keys.observation,
            keys.action,
            ("next", keys.observation),
            ("next", keys.reward),
            ("next", keys.terminated),
        ]

    @property
    def in_keys(self):
        return self._in_keys

    # ----------------------------------------------------------------------------------- Eq. 3
    def vae_loss(self, obs: torch.Tensor, action: torch.Tensor, eps: torch.Tensor | None = None) -> TensorDict:
        """Eq. 3 on ``obs: [N, O], action: [N, A]``; ``eps`` is the reparameterisation noise."""
        if eps is None:
            eps = torch.randn(obs.shape[0], self.vae.latent_dim, device=obs.device)
        loss, recon, kl = self.vae.loss(obs, action, eps)
        return TensorDict({"loss_vae": loss, "vae_recon": recon.detach(), "vae_kl": kl.detach()})

    # ----------------------------------------------------------------------------------- Eq. 4
    @torch.no_grad()
    def next_state_value(self, next_obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """V(s') = max_{a' = D(s', z)} min_l Q^l(s', a') with ``z: [Nc, N, K, latent]`` -> ``[Nc, N]``."""
        value, _ = self.candidates.best_decoded(self.critics.q_a, self.critics.q_b, self.vae, next_obs, z)
        return value

    @torch.no_grad()
    def critic_targets(
        self,
        obs: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        next_obs: torch.Tensor,
        terminated: torch.Tensor,
        z: torch.Tensor,
        uniform_actions: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Training set of Q^A for every critic: Eq. 4 plus the stabilisation of 3.2.1.

        Shapes: ``obs, next_obs: [Nc, N, O]``, ``action, uniform_actions: [Nc, N, A]``,
        ``reward, terminated: [Nc, N]``, ``z: [Nc, N, K, latent]``.
        Returns ``actions: [Nc, N, 2, A]`` (executed, uniform) and ``targets: [Nc, N, 2]``
        (Eq. 4 value, snapshot of Q^A); the state set S' = {S, S} is implicit (both actions of
        row n belong to state n). With ``stabilize=False``: ``[Nc, N, 1, A]`` and ``[Nc, N, 1]``.
        """
        actions = torch.stack([action, uniform_actions], dim=2)
        q_a = self.critics.q_a(obs, actions)
        v_next = self.next_state_value(next_obs, z)
        target = eq4_targets(q_a[..., 0], reward, v_next, terminated, self.alpha, self.gamma)
        if not self.stabilize:
            return actions[:, :, :1], target.unsqueeze(-1)
        return actions, torch.stack([target, q_a[..., 1]], dim=-1)

    # ----------------------------------------------------------------------------- 3.3, Eq. 5
    @torch.no_grad()
    def greedy_actions_and_spread(
        self, obs: torch.Tensor, candidates: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """3.3's ``a* = argmax over uniform candidates: [Nc, N, K, A] -> [Nc, N, A]``, and ``q_spread:
        [Nc, N]``, the max minus the min of its Q over each state's candidates: how much of the
        dueling head's range rho (3.2.2) the critics use (docs/algorithm.md, choice 9)."""
        q_b = self.critics.q_b if self.greedy_q == "min" else None
        best, index, low = self.candidates.best_and_min(self.critics.q_a, q_b, obs, candidates)
        greedy = candidates.gather(2, index[..., None, None].expand(*index.shape, 1, candidates.shape[-1]))
        return greedy.squeeze(2), best - low

    @torch.no_grad()
    def actor_targets(
        self, obs: torch.Tensor, greedy: torch.Tensor, counter_examples: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Eq. 5 for one critic's batch: ``obs: [N, O]``, ``greedy, counter_examples: [N, A]``.

        Returns ``actions: [N, 2, A]`` = A' = {A*, Â} and ``targets: [N, 2]`` = P' after Eq. 5.
        """
        actions = torch.stack([greedy, counter_examples], dim=1)
        return actions, eq5_targets(self.actor_network(obs, actions), self.actor_lambda, self.clip_actor_targets)

    def actor_training_set(self, obs: torch.Tensor, greedy: torch.Tensor, counter_examples) -> tuple[torch.Tensor, ...]:
        """The data of one actor fit on ``obs: [N, O]`` with greedy actions ``[N, A]``, for
        ``actor_objective.loss_fn``: Eq. 5's, or (``actor_kind="vae"``) Eq. 3's on (s, A*)."""
        return self.actor_objective.training_set(self, obs, greedy, counter_examples)

    # ------------------------------------------------------------------------------ TorchRL API
    def batch_tensors(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """``read_batch`` with this loss's keys and device."""
        return read_batch(batch, self.tensor_keys, self.critics.num_critics, self.action_box.low.device)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Diagnostics, the TorchRL way: every loss term once on a ``[Nc, N]`` (or ``[N]``) batch,
        at the current parameters: ``loss_vae`` (critic 0's batch), ``loss_critic`` (all critics,
        on Eq. 4 + 3.2.1 targets computed here without gradient) and ``loss_actor`` (the actor's
        objective, Eq. 5 or Eq. 3, on every critic's greedy actions, pooled). It is not a training
        step: Algorithm 1 swaps Q^A and Q^B, fits each network for several steps on targets fixed
        before them, and fits the actor critic by critic; that is ``CBDPIUpdater.update``, the one
        place that runs it. Backpropagating this sum trains something else."""
        data = self.batch_tensors(tensordict)
        nc, n = data["obs"].shape[:2]
        noise = draw_noise(self, nc, n)
        out = self.vae_loss(data["obs"][0], data["action"][0], noise["vae_eps"])
        actions, targets = self.critic_targets(
            data["obs"],
            data["action"],
            data["reward"],
            data["next_obs"],
            data["terminated"],
            noise["vae_z"][0],
            noise["stabilize_actions"][0],
        )
        out["loss_critic"] = critic_mse(self.critics.q_a, data["obs"], actions, targets)
        greedy, _ = self.greedy_actions_and_spread(data["obs"], noise["greedy_candidates"])
        actor_data = self.actor_training_set(
            data["obs"].reshape(nc * n, -1), greedy.reshape(nc * n, -1), noise["counter_examples"].reshape(nc * n, -1)
        )
        out["loss_actor"] = self.actor_objective.loss_fn(self.actor_network, *actor_data)
        return out


def draw_noise(loss: CBDPILoss, num_critics: int, batch_size: int, training_iterations: int = 1) -> dict:
    """Every random draw of one update (Algorithm 1), so that a reference can replay it.

    ``vae_z`` and ``stabilize_actions`` get a leading dim of ``training_iterations``
    (N_t): each iteration recomputes Eq. 4 with fresh samples.
    """
    nc, n, t = num_critics, batch_size, training_iterations
    return {
        "vae_eps": torch.randn(n, loss.vae.latent_dim, device=loss.action_box.low.device),
        "vae_z": loss.vae.sample_latent(t, nc, n, loss.num_vae_samples, candidate_major=True),
        "stabilize_actions": loss.action_box.sample(t, nc, n),
        "greedy_candidates": loss.action_box.sample(nc, n, loss.num_greedy_samples, candidate_major=True),
        "counter_examples": loss.action_box.sample(nc, n),
        # on the host whatever the device: the order of the actor fits is Python control flow
        "actor_order": torch.randperm(nc, device="cpu"),
    }
