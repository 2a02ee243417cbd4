"""Continuous BDPI's sections of the configuration (``schedule``, ``optim``, ``network``, ``loss``,
``actor``, ``vae``), their choices as Enums and their ranges, next to the algorithm they set.
Free of torch: ``train.py`` checks a command line against them before torch loads. The run's
sections and the root of the schema are in ``cbdpi.config``."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from omegaconf import MISSING

from cbdpi.errors import require, require_layer_widths


class OnReject(StrEnum):  # actor.on_reject: what the actor plays when it rejects every candidate
    proportional = "proportional"
    best = "best"
    uniform = "uniform"


class ActorKind(StrEnum):  # actor.kind
    discriminator = "discriminator"
    vae = "vae"  # the ablation of 4.3


class GreedyQ(StrEnum):  # loss.greedy_q
    min = "min"
    q_a = "q_a"


class ActorUpdate(StrEnum):  # schedule.actor_update
    sequential = "sequential"
    batched = "batched"


class Precision(StrEnum):  # precision
    fp32 = "fp32"
    bf16 = "bf16"


class KLReduction(StrEnum):  # vae.kl_reduction
    mean = "mean"
    sum = "sum"


@dataclass
class ScheduleConfig:
    updates_per_batch: int = MISSING
    training_iterations: int = MISSING
    critic_gradient_steps: int = MISSING
    actor_gradient_steps: int = MISSING
    vae_gradient_steps: int = MISSING
    actor_update: ActorUpdate = MISSING


@dataclass
class OptimConfig:
    critic_lr: float = MISSING
    actor_lr: float = MISSING
    vae_lr: float = MISSING


@dataclass
class NetworkConfig:
    critic_hidden: list[int] = MISSING
    actor_hidden: list[int] = MISSING
    vae_hidden: list[int] = MISSING
    vae_latent: int = MISSING
    dueling: bool = MISSING


@dataclass
class LossConfig:
    alpha: float = MISSING
    gamma: float = MISSING
    actor_lambda: float = MISSING
    rho: float = MISSING
    num_greedy_samples: int = MISSING
    num_vae_samples: int = MISSING
    greedy_q: GreedyQ = MISSING
    stabilize: bool = MISSING
    clip_actor_targets: bool = MISSING


@dataclass
class ActorConfig:
    kind: ActorKind = MISSING
    num_candidates: int = MISSING
    on_reject: OnReject = MISSING


@dataclass
class VAEConfig:
    kl_reduction: KLReduction = MISSING
    clip_actions: bool = MISSING
    latent_clip: float | None = None


def validate_cbdpi_sections(cfg) -> None:
    """The ranges of CBDPI's sections (``cfg`` typed by the schema)."""
    loss, upd = cfg.loss, cfg.schedule
    require(0 < loss.alpha <= 1, "loss.alpha", "the critic learning rate of Eq. 4 must be in (0, 1]", loss.alpha)
    require(0 < loss.actor_lambda <= 1, "loss.actor_lambda", "lambda of Eq. 5 must be in (0, 1]", loss.actor_lambda)
    require(0 <= loss.gamma <= 1, "loss.gamma", "must be in [0, 1]", loss.gamma)
    require(loss.rho > 0, "loss.rho", "the advantage range of the dueling head must be > 0", loss.rho)
    require(loss.num_greedy_samples >= 1, "loss.num_greedy_samples", "must be >= 1", loss.num_greedy_samples)
    require(loss.num_vae_samples >= 1, "loss.num_vae_samples", "must be >= 1", loss.num_vae_samples)
    require(cfg.actor.num_candidates >= 1, "actor.num_candidates", "must be >= 1", cfg.actor.num_candidates)
    for name in ("training_iterations", "updates_per_batch"):
        require(upd[name] >= 1, f"schedule.{name}", "must be >= 1", upd[name])
    for name in ("critic_gradient_steps", "actor_gradient_steps", "vae_gradient_steps"):
        require(upd[name] >= 0, f"schedule.{name}", "must be >= 0", upd[name])
    for name in ("critic_lr", "actor_lr", "vae_lr"):
        require(cfg.optim[name] > 0, f"optim.{name}", "must be > 0", cfg.optim[name])
    for name in ("critic_hidden", "actor_hidden", "vae_hidden"):
        require_layer_widths(f"network.{name}", cfg.network[name])
    require(cfg.network.vae_latent >= 1, "network.vae_latent", "must be >= 1", cfg.network.vae_latent)
    clip = cfg.vae.latent_clip
    require(clip is None or clip > 0, "vae.latent_clip", "must be null or > 0", clip)
