"""Continuous BDPI built from a Hydra config: the acting policy and the ``CBDPILoss`` sized from
an env's specs, and the ``CBDPIUpdater`` around the loss (``cbdpi.algorithms`` lists them with the
peers' builders)."""

from __future__ import annotations

import torch
from torchrl.envs import EnvBase

from cbdpi.algo.actor import DiscriminatorActor, DiscriminatorNetwork, VAEActor
from cbdpi.algo.box import ActionBox
from cbdpi.algo.critics import CriticEnsemble
from cbdpi.algo.loss import CBDPILoss
from cbdpi.algo.updater import CBDPIUpdater
from cbdpi.algo.vae import ConditionalVAE
from cbdpi.machine import resolve_compile, resolve_precision


def make_cbdpi_actor_and_loss(
    cfg, env: EnvBase, device: torch.device | str = "cpu"
) -> tuple[DiscriminatorActor | VAEActor, CBDPILoss]:
    """The acting policy and the loss module (critics, shared VAE), sized from the env's specs."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    action_spec = env.action_spec_unbatched  # one env's action (batched envs add dims)
    box = ActionBox(action_spec.space.low, action_spec.space.high)
    net = cfg.network
    if cfg.actor.kind == "vae":  # the ablation of 4.3: a conditional VAE imitates the greedy actions
        actor_network = ConditionalVAE(obs_dim, box, list(net.actor_hidden), latent_dim=net.vae_latent)
        actor = VAEActor(actor_network, action_spec)
    else:
        actor_network = DiscriminatorNetwork(obs_dim, box.dim, list(net.actor_hidden))
        actor = DiscriminatorActor(
            actor_network, action_spec, num_candidates=cfg.actor.num_candidates, on_reject=cfg.actor.on_reject
        )
    critics = CriticEnsemble(
        cfg.critics, obs_dim, box.dim, list(net.critic_hidden), rho=cfg.loss.rho, dueling=net.dueling
    )
    vae = ConditionalVAE(
        obs_dim,
        box,
        list(net.vae_hidden),
        latent_dim=net.vae_latent,
        kl_reduction=cfg.vae.kl_reduction,
        clip_actions=cfg.vae.clip_actions,
        latent_clip=cfg.vae.latent_clip,
    )
    loss = CBDPILoss(
        actor_network,
        critics,
        vae,
        box,
        alpha=cfg.loss.alpha,
        gamma=cfg.loss.gamma,
        actor_lambda=cfg.loss.actor_lambda,
        num_greedy_samples=cfg.loss.num_greedy_samples,
        num_vae_samples=cfg.loss.num_vae_samples,
        greedy_q=cfg.loss.greedy_q,
        stabilize=cfg.loss.stabilize,
        clip_actor_targets=cfg.loss.clip_actor_targets,
        compile=resolve_compile(cfg),
        actor_kind=cfg.actor.kind,
    )
    return actor.to(device), loss.to(device)


def make_cbdpi_updater(cfg, loss: CBDPILoss) -> CBDPIUpdater:
    """Algorithm 1's schedule and optimisers around ``loss``."""
    upd, optim = cfg.schedule, cfg.optim
    return CBDPIUpdater(
        loss,
        batch_size=cfg.replay_buffer.batch_size,
        training_iterations=upd.training_iterations,
        critic_gradient_steps=upd.critic_gradient_steps,
        actor_gradient_steps=upd.actor_gradient_steps,
        vae_gradient_steps=upd.vae_gradient_steps,
        critic_lr=optim.critic_lr,
        actor_lr=optim.actor_lr,
        vae_lr=optim.vae_lr,
        actor_update=upd.actor_update,
        compile=loss.compiled,
        precision=resolve_precision(cfg.precision, next(loss.parameters()).device),
    )
