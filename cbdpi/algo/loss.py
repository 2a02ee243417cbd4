"""``CBDPILoss``: the critic ensemble, the shared VAE and every equation of Continuous BDPI.

All critic quantities are batched over the ``Nc`` critics: tensors are ``[Nc, N, ...]``, one batch
of ``N`` experiences per critic (Algorithm 1). The methods are the pieces the update schedule
(``cbdpi.algo.updater``) strings together; ``forward`` evaluates every loss term once on a batch, the
TorchRL way, for logging or for users who write their own loop.

Equations (paper numbering):
    Eq. 3   ``vae_loss``             L = L_recon + 1/2 L_KL
    Eq. 4   ``critic_targets``       Q = Q^A + alpha (r + gamma V(s') - Q^A),
            ``next_state_value``     V(s') = max over VAE samples a' of min_l Q^l(s', a')
    3.2.1   ``critic_targets``       S' = {S, S}, A' = {A, uniform}, Q' = {Eq. 4, Q^A(S, uniform)}
    3.3     ``greedy_actions``       best of uniform actions under Q^A or min(Q^A, Q^B)
    Eq. 5   ``actor_targets``        P+ += lambda on greedy actions, P- -= lambda on counter-examples
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from cbdpi.algo.actor import DiscriminatorNetwork
from cbdpi.algo.box import ActionBox
from cbdpi.algo.critics import CriticEnsemble, StackedQNetwork
from cbdpi.algo.vae import ConditionalVAE

GREEDY_Q = ("min", "q_a")

# Eager evaluation of many candidates per state is done in chunks of about this many hidden
# activations, so that a chunk stays in cache instead of streaming gigabytes through memory.
_EAGER_CHUNK_ELEMENTS = 1 << 23

# Inductor stops fusing a pointwise chain once it reads more than 12 inputs and materialises the
# [Nc, N, K, H] activations instead; the VAE decoder's 8 latent inputs cross that line (10x
# slower, measured). Raising the thresholds keeps each candidate evaluation one fused loop.
_COMPILE_OPTIONS = {
    "realize_reads_threshold": 64,
    "realize_opcount_threshold": 256,
    "realize_cpu_opcount_threshold": 256,
    "realize_acc_reads_threshold": 64,
    "realize_cpu_acc_reads_threshold": 64,
}


def _q_candidates(q_a: StackedQNetwork, q_b: StackedQNetwork | None, obs, actions) -> torch.Tensor:
    """Q^A(s, a) or min(Q^A, Q^B)(s, a) for ``actions: [Nc, N, K, A]``; state parts once per state."""
    q = q_a(obs, actions)
    return q if q_b is None else torch.minimum(q, q_b(obs, actions))


def _best_candidate(q_a, q_b, obs, actions) -> tuple[torch.Tensor, torch.Tensor]:
    return _q_candidates(q_a, q_b, obs, actions).max(-1)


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


def _decode(vae: ConditionalVAE, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """Decoder actions for ``z: [Nc, N, K, latent]`` at ``obs: [Nc, N, O]`` -> ``[Nc, N, K, A]``."""
    nc, n, k, _ = z.shape
    return vae.decode(obs.reshape(nc * n, -1), z.reshape(nc * n, k, -1)).view(nc, n, k, -1)


def _best_candidate_and_min(q_a, q_b, obs, actions) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``_best_candidate`` plus the smallest Q over the candidates (for ``q_spread``)."""
    q = _q_candidates(q_a, q_b, obs, actions)
    value, index = q.max(-1)
    return value, index, q.amin(-1)


def _best_vae_candidate(q_a, q_b, vae: ConditionalVAE, obs, z) -> tuple[torch.Tensor, torch.Tensor]:
    return _best_candidate(q_a, q_b, obs, _decode(vae, obs, z))


# The compiled forms of the three candidate evaluations above: same results, computed
# candidate-major (``StackedQNetwork.candidates``, ``ConditionalVAE.decode_candidates``), the form
# inductor turns into one loop per evaluation vectorised across candidates.
def _fused_q_candidates(q_a, q_b, obs, actions_t) -> torch.Tensor:
    q = q_a.candidates(obs, actions_t)
    return q if q_b is None else torch.minimum(q, q_b.candidates(obs, actions_t))


def _fused_best_candidate_and_min(q_a, q_b, obs, actions):
    q = _fused_q_candidates(q_a, q_b, obs, actions.transpose(-1, -2))
    value, index = q.max(-1)
    return value, index, q.amin(-1)


def _fused_decode(vae: ConditionalVAE, obs, z):
    nc, n, k, latent = z.shape
    z_t = z.reshape(nc * n, k, latent).transpose(-1, -2)
    return vae.decode_candidates(obs.reshape(nc * n, -1), z_t).view(nc, n, -1, k)


def _fused_best_of(q_a, q_b, obs, actions_t):
    return _fused_q_candidates(q_a, q_b, obs, actions_t).max(-1)


class CBDPILoss(LossModule):
    """Continuous BDPI's loss module: ``Nc`` dueling critics (Q^A, Q^B each) and one shared VAE.

    Args:
        actor_network: the ``DiscriminatorNetwork`` pi(s, a) (its parameters are trained by the
            actor terms; the loss never owns the acting policy).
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
        actor_network: DiscriminatorNetwork,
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
    ):
        super().__init__()
        if greedy_q not in GREEDY_Q:
            raise ValueError(f"loss.greedy_q must be one of {GREEDY_Q}, got {greedy_q!r}")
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
        if self.fused:
            self._best_candidate_and_min = torch.compile(
                _fused_best_candidate_and_min, dynamic=False, options=_COMPILE_OPTIONS
            )
            # two graphs: in one, inductor inlines the decoder into the Q loop and recomputes it
            decode = torch.compile(_fused_decode, dynamic=False, options=_COMPILE_OPTIONS)
            best_of = torch.compile(_fused_best_of, dynamic=False, options=_COMPILE_OPTIONS)

            def best_vae_candidate(q_a, q_b, vae, obs, z):
                return best_of(q_a, q_b, obs, decode(vae, obs, z))

            self._best_vae_candidate = best_vae_candidate
        else:  # eager, or deeper networks: chunks of the matmul form
            self._best_candidate_and_min = self._chunked(_best_candidate_and_min)
            self._best_vae_candidate = self._chunked(_best_vae_candidate)
        self._set_in_keys()

    @property
    def num_critics(self) -> int:
        return self.critics.num_critics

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

    def _chunked(self, best_fn):
        """Eager version of ``best_fn`` that walks the candidates (last-but-one dim) in chunks.

        ``best_fn`` returns ``(value, index)`` or ``(value, index, min)``; the chunks' results are
        combined into those of one call on all candidates.
        """

        def run(*args):
            candidates = args[-1]
            nc, n, k, _ = candidates.shape
            hidden = self.critics.q_a.advantage.w_state.shape[-1]
            chunk = max(1, _EAGER_CHUNK_ELEMENTS // (nc * n * hidden))
            best = None
            for start in range(0, k, chunk):
                out = best_fn(*args[:-1], candidates[:, :, start : start + chunk])
                if best is None:
                    best = list(out)
                    continue
                better = out[0] > best[0]
                best[0] = torch.where(better, out[0], best[0])
                best[1] = torch.where(better, out[1] + start, best[1])
                if len(out) > 2:
                    best[2] = torch.minimum(out[2], best[2])
            return tuple(best)

        return run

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
        value, _ = self._best_vae_candidate(self.critics.q_a, self.critics.q_b, self.vae, next_obs, z)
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
        bootstrap = self.gamma * (~terminated).to(reward.dtype) * v_next
        q_executed = q_a[..., 0]
        target = q_executed + self.alpha * (reward + bootstrap - q_executed)
        if not self.stabilize:
            return actions[:, :, :1], target.unsqueeze(-1)
        return actions, torch.stack([target, q_a[..., 1]], dim=-1)

    def critic_loss(self, obs: torch.Tensor, actions: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """``critic_mse`` of the current Q^A slot."""
        return critic_mse(self.critics.q_a, obs, actions, targets)

    # ----------------------------------------------------------------------------- 3.3, Eq. 5
    @torch.no_grad()
    def greedy_actions(self, obs: torch.Tensor, candidates: torch.Tensor) -> torch.Tensor:
        """``a* = argmax over uniform candidates`` (3.3), ``candidates: [Nc, N, K, A] -> [Nc, N, A]``."""
        return self.greedy_actions_and_spread(obs, candidates)[0]

    @torch.no_grad()
    def greedy_actions_and_spread(
        self, obs: torch.Tensor, candidates: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``greedy_actions`` and ``q_spread: [Nc, N]``, the max minus the min of the greedy step's Q
        over each state's candidates: how much of the dueling head's range rho (3.2.2) the
        critics use. Near rho, the sigmoid saturates and rho is too small for the rewards;
        near 0, the critics cannot tell actions apart yet (README, choice 9)."""
        q_b = self.critics.q_b if self.greedy_q == "min" else None
        best, index, low = self._best_candidate_and_min(self.critics.q_a, q_b, obs, candidates)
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
        probs = self.actor_network(obs, actions)
        step = torch.tensor([self.actor_lambda, -self.actor_lambda], dtype=probs.dtype, device=probs.device)
        targets = probs + step
        return actions, targets.clamp(0.0, 1.0) if self.clip_actor_targets else targets

    def actor_loss(self, obs: torch.Tensor, actions: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """``actor_mse`` of the actor network."""
        return actor_mse(self.actor_network, obs, actions, targets)

    # ------------------------------------------------------------------------------ TorchRL API
    def batch_tensors(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """Read a ``[Nc, N]`` (or ``[N]``: shared by all critics) batch with ``tensor_keys``."""
        keys = self.tensor_keys
        if batch.ndim == 1:
            batch = batch.expand(self.num_critics, *batch.shape)
        return {
            "obs": batch[keys.observation].float(),
            "action": batch[keys.action].float(),
            "reward": batch["next", keys.reward].float().reshape(batch.shape),
            "next_obs": batch["next", keys.observation].float(),
            "terminated": batch["next", keys.terminated].bool().reshape(batch.shape),
        }

    def draw_noise(self, num_critics: int, batch_size: int, training_iterations: int = 1) -> dict:
        """Every random draw of one update (Algorithm 1), so that a reference can replay it.

        ``vae_z`` and ``stabilize_actions`` get a leading dim of ``training_iterations``
        (N_t): each iteration recomputes Eq. 4 with fresh samples.
        """
        nc, n, t = num_critics, batch_size, training_iterations
        return {
            "vae_eps": torch.randn(n, self.vae.latent_dim, device=self.action_box.low.device),
            "vae_z": self.vae.sample_latent(t, nc, n, self.num_vae_samples, candidate_major=True),
            "stabilize_actions": self.action_box.sample(t, nc, n),
            "greedy_candidates": self.action_box.sample(nc, n, self.num_greedy_samples, candidate_major=True),
            "counter_examples": self.action_box.sample(nc, n),
            "actor_order": torch.randperm(nc),
        }

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Every loss term once on a ``[Nc, N]`` (or ``[N]``) batch: ``loss_vae`` (on critic 0's
        batch), ``loss_critic`` (all critics, Eq. 4 targets) and ``loss_actor`` (Eq. 5 targets of
        every critic's greedy actions, pooled). Targets are computed without gradient."""
        data = self.batch_tensors(tensordict)
        nc, n = data["obs"].shape[:2]
        noise = self.draw_noise(nc, n)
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
        out["loss_critic"] = self.critic_loss(data["obs"], actions, targets)
        greedy = self.greedy_actions(data["obs"], noise["greedy_candidates"])
        obs_flat = data["obs"].reshape(nc * n, -1)
        if isinstance(self.actor_network, ConditionalVAE):  # actor.kind=vae (ablation of 4.3)
            eps = torch.randn(nc * n, self.actor_network.latent_dim, device=obs_flat.device)
            out["loss_actor"] = vae_elbo_loss(self.actor_network, obs_flat, greedy.reshape(nc * n, -1), eps)
            return out
        actor_actions, actor_targets = self.actor_targets(
            obs_flat, greedy.reshape(nc * n, -1), noise["counter_examples"].reshape(nc * n, -1)
        )
        out["loss_actor"] = self.actor_loss(obs_flat, actor_actions, actor_targets)
        return out
