"""Soft Actor-Critic baseline from TorchRL parts, in the shape of TorchRL's sota-implementations/sac.

``make_sac_actor_and_loss`` builds the tanh-Gaussian actor and the ``SACLoss`` (twin Q critics
with target copies, tuned entropy coefficient); ``make_sac_updater`` the ``ActorCriticUpdater``
that steps actor, critics and entropy coefficient each update, then the target critics.
``algo=sac`` is the paper's SAC (4.2); ``algo=sac_zoo`` the same code with rl-baselines3-zoo's
tuned settings.

Bootstrapping stops on ``("next", "terminated")`` only (TorchRL's TD(0) estimator reads the
loss's ``terminated`` key): a time-limit truncation still bootstraps from the next state.
"""

from __future__ import annotations

import torch
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators

from cbdpi.baselines.config import BASELINE_SECTIONS
from cbdpi.baselines.networks import env_dims, mlp, q_network, tanh_gaussian_actor
from cbdpi.baselines.updater import ActorCriticUpdater, Phase, zero_step

METRICS = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")
LOSSES = ("loss_actor", "loss_qvalue", "loss_alpha")


def target_entropy(setting):
    return setting if setting == "auto" else float(setting)


def make_sac_actor_and_loss(cfg, env: EnvBase, device: torch.device | str = "cpu", loss_class=SACLoss, **loss_kwargs):
    """The acting policy and the ``SACLoss`` around it (``loss_class``: ``TQCLoss`` for TQC, with
    its own ``loss_kwargs``), sized from the env's specs, on ``device``. The actor's parameters
    are the loss's ``actor_network_params``: updates show in the acting policy."""
    section = cfg[BASELINE_SECTIONS[cfg.algo]]  # sac for algo=sac and sac_zoo, tqc for TQC
    obs_dim, action_dim = env_dims(env)
    body = mlp(obs_dim, 2 * action_dim, section.hidden, device)
    actor = tanh_gaussian_actor(env, body, section.scale_lb, device)
    out_features = loss_kwargs.pop("out_features", 1)
    qvalue = q_network(env, out_features, section.hidden, device)
    # built from on-device modules (as sota-implementations/sac): the loss then shares their parameters
    loss = loss_class(
        actor,
        qvalue,
        num_qvalue_nets=section.num_qvalue_nets,
        alpha_init=section.init_alpha,
        target_entropy=target_entropy(section.target_entropy),
        delay_qvalue=True,
        **loss_kwargs,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=section.gamma)
    return actor, loss


def make_sac_updater(cfg, loss: SACLoss) -> ActorCriticUpdater:
    """Each update: one backward of the three losses (the actor loss reads detached critic
    parameters, the critic target is computed without gradient, the alpha loss reads a detached
    log-prob, so each optimiser gets its own loss's gradient), an Adam step each, then a Polyak
    step of the target critics."""
    name = BASELINE_SECTIONS[cfg.algo]
    section = cfg[name]
    lr = section.lr
    actor_params = list(loss.actor_network_params.values(True, True))
    optimizers = {
        "actor": torch.optim.Adam(actor_params, lr=lr),
        "critic": torch.optim.Adam(list(loss.qvalue_network_params.values(True, True)), lr=lr),
        "alpha": torch.optim.Adam([loss.log_alpha], lr=lr),
    }
    target_updater = SoftUpdate(loss, tau=section.tau)

    def step(batch):
        loss_td = loss(batch)
        zero_step(optimizers.values(), {key: loss_td[key] for key in LOSSES})
        target_updater.step()
        return {key: loss_td[key].detach() for key in METRICS}

    hint = f"lower {name}.lr or check rewards/observations for NaN"
    return ActorCriticUpdater(
        loss,
        [Phase("sac", step)],
        optimizers,
        batch_size=cfg.replay_buffer.batch_size,
        target_updater=target_updater,
        compile=cfg.compile,
        hint=hint,
    )


__all__ = ["ProbabilisticActor", "make_sac_actor_and_loss", "make_sac_updater"]
