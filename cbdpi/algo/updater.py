"""The update schedule of Algorithm 1: VAE, critics, then the actor, once per update.

One call of ``CBDPIUpdater.update`` is one pass of Algorithm 1's outer loop:

    for every critic i in random order:
        E <- N experiences sampled from the buffer
        if i = 0: train the shared VAE on (s, a) from E                      (3.1.1, Eq. 3)
        for N_t training iterations:
            swap Q^A,i and Q^B,i; compute Eq. 4; S' = {S, S}, A' = {A, Ã}     (3.1.2, 3.2.1)
            fit Q^A,i on (S', A') -> Q' for several gradient steps
        A* <- greedy actions of critic i on E                                 (3.3)
        fit pi on Eq. 5's targets for several gradient steps                  (3.3.3, Eq. 5)

The critics never read the actor, so all Nc critics are trained at once, batched (their results
are exactly those of the sequential loop). The VAE is trained first, on critic 0's batch, so every
critic's Eq. 4 uses the VAE of this update (Algorithm 1 would let the critics visited before
critic 0 use the previous update's VAE; the difference is one VAE step). The actor, which every
critic updates in turn, keeps the paper's sequential per-critic order in a random permutation
(``actor_update="sequential"``); ``"batched"`` pools the Nc batches into one actor fit instead.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch.profiler import record_function

from cbdpi.algo.config import ActorUpdate, Precision
from cbdpi.algo.fit import make_fit
from cbdpi.algo.loss import CBDPILoss, critic_mse, draw_noise, vae_elbo_loss
from cbdpi.errors import NON_FINITE_HINT, check_finite


class CBDPIUpdater:
    """Optimisers and gradient-step counts around a ``CBDPILoss`` (Algorithm 1).

    Each critic slot (Nc stacked Q-networks) has one Adam, so Q^B's Adam state stays idle while
    Q^A trains, as with separate optimisers per network; the VAE and the actor have one each.
    ``compile``: compiled ``AdamFit`` fits instead of ``torch.optim.Adam`` loops (``cbdpi.algo.fit``).
    """

    def __init__(
        self,
        loss: CBDPILoss,
        *,
        batch_size: int = 512,
        training_iterations: int = 1,
        critic_gradient_steps: int = 10,
        actor_gradient_steps: int = 10,
        vae_gradient_steps: int = 10,
        critic_lr: float = 1e-4,
        actor_lr: float = 1e-4,
        vae_lr: float = 1e-4,
        actor_update: str = "sequential",
        compile: bool = False,
        precision: str = "fp32",
    ):
        actor_update = ActorUpdate(actor_update).value  # a ValueError naming the allowed values
        self.loss = loss
        self.batch_size = batch_size
        self.training_iterations = training_iterations
        self.critic_gradient_steps = critic_gradient_steps
        self.actor_gradient_steps = actor_gradient_steps
        self.vae_gradient_steps = vae_gradient_steps
        self.actor_update = actor_update
        precision = Precision(precision).value
        self.precision = precision
        # bf16 where it measurably speeds the update up: the critic fits' matmuls; the actor's and
        # the VAE's small fits ran slower under autocast (its casts cost more than their matmuls
        # gain), so they stay fp32 (docs/performance.md).
        low = torch.bfloat16 if precision == "bf16" else None
        self.critic_fits = [make_fit(slot, critic_mse, critic_lr, compile, low) for slot in loss.critics.slots]
        # Eq. 5, or Eq. 3 on (s, A*) for the VAE actor of 4.3's ablation: the loss's actor_kind
        self.actor_fit = make_fit(loss.actor_network, loss.actor_objective.loss_fn, actor_lr, compile)
        self.vae_fit = make_fit(loss.vae, vae_elbo_loss, vae_lr, compile)
        self.num_updates = 0

    def sample(self, replay_buffer) -> TensorDictBase:
        """One batch of ``batch_size`` experiences per critic: a ``[Nc, N]`` tensordict."""
        nc, n = self.loss.critics.num_critics, self.batch_size
        return replay_buffer.sample(nc * n).reshape(nc, n)

    def update(self, batch: TensorDictBase, noise: dict | None = None) -> TensorDict:
        """One pass of Algorithm 1 on a ``[Nc, N]`` batch; returns scalar metrics."""
        loss = self.loss
        data = loss.batch_tensors(batch)
        obs = data["obs"]
        nc, n = obs.shape[:2]
        if noise is None:
            with record_function("cbdpi.noise"):
                noise = draw_noise(loss, nc, n, self.training_iterations)
        metrics = {}

        # The shared VAE, trained by critic 0 only (3.1, "if i = 0").
        with record_function("cbdpi.vae_fit"):
            metrics["loss_vae"] = self.vae_fit(
                obs[0], data["action"][0], noise["vae_eps"], steps=self.vae_gradient_steps
            )

        # All critics at once: N_t iterations of swap, Eq. 4 (+ 3.2.1), gradient steps.
        critic_losses, executed_targets = [], []
        for t in range(self.training_iterations):
            loss.critics.swap()
            with record_function("cbdpi.critic_targets"):
                actions, targets = loss.critic_targets(
                    obs,
                    data["action"],
                    data["reward"],
                    data["next_obs"],
                    data["terminated"],
                    noise["vae_z"][t],
                    noise["stabilize_actions"][t],
                )
            critic_fit = self.critic_fits[int(loss.critics.a_slot)]
            with record_function("cbdpi.critic_fits"):
                critic_losses.append(critic_fit(obs, actions, targets, steps=self.critic_gradient_steps))
            executed_targets.append(targets[..., 0].mean())
        # means over the N_t iterations, so that both networks of every critic are reported
        metrics["loss_critic"] = torch.stack(critic_losses).mean() / nc
        metrics["q_target_executed"] = torch.stack(executed_targets).mean()

        # The actor: greedy actions of every critic (3.3), then Eq. 5 fits.
        with record_function("cbdpi.greedy"):
            greedy, q_spread = loss.greedy_actions_and_spread(obs, noise["greedy_candidates"])
        metrics["q_spread"] = q_spread.mean()
        counter = noise["counter_examples"]
        with record_function("cbdpi.actor_fits"):
            if self.actor_update == "sequential":
                order = noise["actor_order"].tolist()
                metrics["loss_actor"] = torch.stack(
                    [self._fit_actor(obs[i], greedy[i], counter[i]) for i in order]
                ).mean()
            else:
                metrics["loss_actor"] = self._fit_actor(
                    obs.reshape(nc * n, -1), greedy.reshape(nc * n, -1), counter.reshape(nc * n, -1)
                )

        out = TensorDict(metrics)
        self._check_finite(out)
        self.num_updates += 1
        return out

    def _fit_actor(self, obs, greedy, counter) -> torch.Tensor:
        data = self.loss.actor_training_set(obs, greedy, counter)
        return self.actor_fit(*data, steps=self.actor_gradient_steps)

    def _check_finite(self, metrics: TensorDict) -> None:
        losses = [(k, v) for k, v in metrics.items() if k.startswith("loss") and not self._skipped(k)]
        check_finite(losses, f" during update {self.num_updates + 1}: {NON_FINITE_HINT}")

    def _skipped(self, key: str) -> bool:
        # a term with zero gradient steps reports NaN by design
        steps = {
            "loss_vae": self.vae_gradient_steps,
            "loss_critic": self.critic_gradient_steps,
            "loss_actor": self.actor_gradient_steps,
        }
        return steps.get(key, 1) == 0

    def state_dict(self) -> dict:
        return {
            "critic_fits": [fit.state_dict() for fit in self.critic_fits],
            "actor_fit": self.actor_fit.state_dict(),
            "vae_fit": self.vae_fit.state_dict(),
            "num_updates": self.num_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        for fit, fit_state in zip(self.critic_fits, state["critic_fits"], strict=True):
            fit.load_state_dict(fit_state)
        self.actor_fit.load_state_dict(state["actor_fit"])
        self.vae_fit.load_state_dict(state["vae_fit"])
        self.num_updates = state["num_updates"]
