"""CrossQ (Bhatt et al., ICLR 2024) from TorchRL's ``CrossQLoss``: SAC without target networks,
whose critics (and actor) batch-renormalise their inputs and hidden layers, and whose critic
loss runs (s, a) and (s', a') through the critics as one batch, so both halves share the
normalisation statistics. The actor and entropy coefficient step every ``crossq.policy_delay``
updates, the critics every update; Adam with beta1 = 0.5.

Normalisation modes, as the reference implementation (sbx) sets them:
- acting and evaluation: every layer in eval mode (running statistics), set after each update;
- critic step: critics in train mode; the next action a' comes from the actor in eval mode
  (TorchRL's ``CrossQLoss`` would draw it in whatever mode the actor is in, i.e. train mode,
  updating the actor's running statistics with next states: ``ReferenceModeCrossQLoss`` puts the
  actor in eval mode for it);
- actor step: actor in train mode, critics in eval mode (``CrossQLoss.actor_loss`` does the latter).
The warm-up of ``BatchRenorm`` counts each layer's training passes: one per critic step for the
critics, one per actor step for the actor, as sbx counts them.
"""

from __future__ import annotations

import contextlib

import torch
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import ValueOperator
from torchrl.objectives import CrossQLoss, ValueEstimators

from cbdpi.baselines.networks import env_dims, renorm_mlp, tanh_gaussian_actor
from cbdpi.baselines.sac import target_entropy
from cbdpi.baselines.updater import ActorCriticUpdater, Phase, zero_step


class ReferenceModeCrossQLoss(CrossQLoss):
    """``CrossQLoss`` whose critic loss draws a' from the actor in eval mode (module docstring)."""

    def qvalue_loss(self, tensordict):
        was_training = self.actor_network.training
        self.actor_network.eval()
        try:
            return super().qvalue_loss(tensordict)
        finally:
            self.actor_network.train(was_training)


def make_crossq_actor_and_loss(cfg, env: EnvBase, device: torch.device | str = "cpu"):
    cq = cfg.crossq
    obs_dim, action_dim = env_dims(env)
    body = renorm_mlp(obs_dim, 2 * action_dim, cq.actor_hidden, cq.renorm_momentum, cq.renorm_warmup, device)
    actor = tanh_gaussian_actor(env, body, cq.scale_lb, device)
    critic = renorm_mlp(obs_dim + action_dim, 1, cq.critic_hidden, cq.renorm_momentum, cq.renorm_warmup, device)
    qvalue = ValueOperator(_Concat(critic), in_keys=["observation", "action"])
    loss = ReferenceModeCrossQLoss(
        actor,
        qvalue,
        num_qvalue_nets=cq.num_qvalue_nets,
        loss_function="l2",
        alpha_init=cq.init_alpha,
        target_entropy=target_entropy(cq.target_entropy),
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cq.gamma)
    actor.eval()
    loss.qvalue_network.eval()
    return actor, loss


class _Concat(nn.Module):
    """``net(cat(observation, action))``: a ``ValueOperator`` passes its in_keys as arguments."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([observation, action], -1))


def make_crossq_updater(cfg, loss: CrossQLoss) -> ActorCriticUpdater:
    cq = cfg.crossq
    betas = tuple(cq.adam_betas)
    optimizers = {
        "actor": torch.optim.Adam(list(loss.actor_network_params.values(True, True)), lr=cq.lr, betas=betas),
        "critic": torch.optim.Adam(list(loss.qvalue_network_params.values(True, True)), lr=cq.lr, betas=betas),
        "alpha": torch.optim.Adam([loss.log_alpha], lr=cq.lr),
    }
    actor, critic = loss.actor_network, loss.qvalue_network

    def critic_step(batch):
        loss_qvalue, _ = loss.qvalue_loss(batch)
        zero_step([optimizers["critic"]], {"loss_qvalue": loss_qvalue})
        return {"loss_qvalue": loss_qvalue.detach()}

    def actor_step(batch):
        loss_actor, meta = loss.actor_loss(batch)
        loss_alpha = loss.alpha_loss(log_prob=meta["log_prob"])
        zero_step([optimizers["actor"], optimizers["alpha"]], {"loss_actor": loss_actor, "loss_alpha": loss_alpha})
        return {
            "loss_actor": loss_actor.detach(),
            "loss_alpha": loss_alpha.detach(),
            "alpha": loss._alpha.detach(),
            "entropy": -meta["log_prob"].mean().detach(),
        }

    @contextlib.contextmanager
    def modes(actor_training: bool):
        critic.train()
        actor.train(actor_training)
        try:
            yield
        finally:  # acting and evaluation use the running statistics
            actor.eval()
            critic.eval()

    return ActorCriticUpdater(
        loss,
        [
            Phase("critic", critic_step, modes=lambda: modes(False)),
            Phase("actor", actor_step, every=cq.policy_delay, modes=lambda: modes(True)),
        ],
        optimizers,
        batch_size=cfg.replay_buffer.batch_size,
        compile=cfg.compile,
        hint="lower crossq.lr or check rewards/observations for NaN",
    )
