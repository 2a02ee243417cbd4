"""Errors that stop a run at start with one line naming the setting at fault."""

from __future__ import annotations

import os
from collections.abc import Mapping

from omegaconf import OmegaConf


class ConfigError(ValueError):
    """A setting is invalid. The message starts with the setting's dotted name."""


def _require(condition: bool, setting: str, message: str, value) -> None:
    if not condition:
        raise ConfigError(f"{setting}={value!r}: {message}")


def _require_layer_widths(setting: str, widths) -> None:
    sizes = list(widths)
    _require(
        len(sizes) >= 1 and all(isinstance(h, int) and h >= 1 for h in sizes),
        setting,
        "must be a non-empty list of positive layer widths",
        sizes,
    )


NUMERIC_SETTINGS = (
    "seed",
    "replay_buffer.batch_size",
    "replay_buffer.capacity",
    "collector.total_frames",
    "collector.frames_per_batch",
    "collector.init_random_frames",
    "schedule.updates_per_batch",
    "schedule.training_iterations",
    "schedule.critic_gradient_steps",
    "schedule.actor_gradient_steps",
    "schedule.vae_gradient_steps",
    "optim.critic_lr",
    "optim.actor_lr",
    "optim.vae_lr",
    "network.vae_latent",
    "loss.alpha",
    "loss.gamma",
    "loss.actor_lambda",
    "loss.rho",
    "loss.num_greedy_samples",
    "loss.num_vae_samples",
    "actor.num_candidates",
    "logger.log_interval",
    "eval.interval",
    "eval.episodes",
    "checkpoint.interval",
    "env.num_envs",
    "collector.num_collectors",
)


def validate_config(cfg: Mapping) -> None:
    """Check every numeric setting before anything is built (cheap, no env needed)."""
    for setting in NUMERIC_SETTINGS:
        value = OmegaConf.select(cfg, setting)
        _require(isinstance(value, int | float) and not isinstance(value, bool), setting, "must be a number", value)
    _require(isinstance(cfg.critics, int) and cfg.critics >= 1, "critics", "needs at least 1 critic", cfg.critics)
    rb, col, loss, upd = cfg.replay_buffer, cfg.collector, cfg.loss, cfg.schedule
    _require(rb.batch_size >= 1, "replay_buffer.batch_size", "must be >= 1", rb.batch_size)
    _require(rb.capacity >= 1, "replay_buffer.capacity", "must be >= 1", rb.capacity)
    _require(
        rb.batch_size <= rb.capacity,
        "replay_buffer.batch_size",
        f"is larger than replay_buffer.capacity={rb.capacity}: the buffer can never fill a batch",
        rb.batch_size,
    )
    _require(col.total_frames >= 1, "collector.total_frames", "must be >= 1", col.total_frames)
    _require(col.frames_per_batch >= 1, "collector.frames_per_batch", "must be >= 1", col.frames_per_batch)
    _require(col.init_random_frames >= 0, "collector.init_random_frames", "must be >= 0", col.init_random_frames)
    _require(0 < loss.alpha <= 1, "loss.alpha", "the critic learning rate of Eq. 4 must be in (0, 1]", loss.alpha)
    _require(0 < loss.actor_lambda <= 1, "loss.actor_lambda", "lambda of Eq. 5 must be in (0, 1]", loss.actor_lambda)
    _require(0 <= loss.gamma <= 1, "loss.gamma", "must be in [0, 1]", loss.gamma)
    _require(loss.rho > 0, "loss.rho", "the advantage range of the dueling head must be > 0", loss.rho)
    _require(loss.num_greedy_samples >= 1, "loss.num_greedy_samples", "must be >= 1", loss.num_greedy_samples)
    _require(loss.num_vae_samples >= 1, "loss.num_vae_samples", "must be >= 1", loss.num_vae_samples)
    _require(cfg.actor.num_candidates >= 1, "actor.num_candidates", "must be >= 1", cfg.actor.num_candidates)
    for name in ("training_iterations", "updates_per_batch"):
        _require(upd[name] >= 1, f"schedule.{name}", "must be >= 1", upd[name])
    for name in ("critic_gradient_steps", "actor_gradient_steps", "vae_gradient_steps"):
        _require(upd[name] >= 0, f"schedule.{name}", "must be >= 0", upd[name])
    for name in ("critic_lr", "actor_lr", "vae_lr"):
        _require(cfg.optim[name] > 0, f"optim.{name}", "must be > 0", cfg.optim[name])
    for name in ("critic_hidden", "actor_hidden", "vae_hidden"):
        _require_layer_widths(f"network.{name}", cfg.network[name])
    _require(cfg.network.vae_latent >= 1, "network.vae_latent", "must be >= 1", cfg.network.vae_latent)
    # the allowed values are the ones the modules themselves accept
    from cbdpi.algo.actor import ACTOR_KINDS, ON_REJECT
    from cbdpi.algo.loss import GREEDY_Q
    from cbdpi.algo.updater import ACTOR_UPDATES
    from cbdpi.algo.vae import KL_REDUCTIONS

    choices = {
        "loss.greedy_q": (loss.greedy_q, GREEDY_Q),
        "actor.on_reject": (cfg.actor.on_reject, ON_REJECT),
        "actor.kind": (cfg.actor.kind, ACTOR_KINDS),
        "schedule.actor_update": (upd.actor_update, ACTOR_UPDATES),
        "vae.kl_reduction": (cfg.vae.kl_reduction, KL_REDUCTIONS),
    }
    for setting, (value, allowed) in choices.items():
        _require(value in allowed, setting, f"must be one of {allowed}", value)
    clip = cfg.vae.latent_clip
    _require(clip is None or clip > 0, "vae.latent_clip", "must be null or > 0", clip)
    _require(cfg.threads is None or cfg.threads >= 1, "threads", "must be null or >= 1", cfg.threads)
    _require(
        cfg.checkpoint.interval >= 0,
        "checkpoint.interval",
        "must be >= 0 (0: only at the end)",
        cfg.checkpoint.interval,
    )
    _require(cfg.logger.log_interval >= 1, "logger.log_interval", "must be >= 1", cfg.logger.log_interval)
    backends = ("csv", "wandb", "tensorboard", "none")
    _require(cfg.logger.backend in backends, "logger.backend", f"must be one of {backends}", cfg.logger.backend)
    _require(cfg.eval.interval >= 0, "eval.interval", "must be >= 0 (0 disables evaluation)", cfg.eval.interval)
    _require(cfg.eval.episodes >= 1, "eval.episodes", "must be >= 1", cfg.eval.episodes)
    algos = ("cbdpi", "sac")
    _require(cfg.get("algo") in algos, "algo", f"must be one of {algos} (the config group algo=...)", cfg.get("algo"))
    if cfg.algo == "sac":
        sac = cfg.sac
        _require(isinstance(sac.lr, int | float) and sac.lr > 0, "sac.lr", "must be > 0", sac.lr)
        _require(isinstance(sac.tau, int | float) and 0 < sac.tau <= 1, "sac.tau", "must be in (0, 1]", sac.tau)
        _require(0 <= sac.gamma <= 1, "sac.gamma", "must be in [0, 1]", sac.gamma)
        _require_layer_widths("sac.hidden", sac.hidden)
    env, num_envs = cfg.env, cfg.env.num_envs
    _require(num_envs >= 1, "env.num_envs", "must be >= 1", num_envs)
    _require(col.num_collectors >= 1, "collector.num_collectors", "must be >= 1", col.num_collectors)
    per_batch = num_envs * col.num_collectors
    _require(
        col.frames_per_batch % per_batch == 0,
        "collector.frames_per_batch",
        f"must be a multiple of env.num_envs x collector.num_collectors = {per_batch} (one step of every env)",
        col.frames_per_batch,
    )
    keys = env.get("observation_keys")
    _require(keys is None or len(keys) >= 1, "env.observation_keys", "must be null or a non-empty list", keys)
    _require(isinstance(cfg.device, str), "device", "must be auto, cpu, cuda or cuda:N", cfg.device)
    resume = cfg.get("resume")
    _require(resume is None or isinstance(resume, str), "resume", "must be a run directory", resume)


# Settings a resumed run may change: how long it runs and how it uses the machine. Anything else
# would make the resumed run a different experiment than the one its checkpoint belongs to.
RESUME_OVERRIDES = (
    "resume",
    "collector.total_frames",
    "threads",
    "compile",
    "device",
    "checkpoint.interval",
    "eval.interval",
    "eval.episodes",
)


def resume_config(cfg: Mapping, run_dir: str, overrides: list[str]):
    """The configuration of the run in ``run_dir`` (its saved ``config.yaml``), with the command
    line's ``overrides`` applied where they are in ``RESUME_OVERRIDES``; a clear error otherwise."""
    given = cfg.resume
    if not os.path.isdir(run_dir):
        raise ConfigError(f"resume={given!r}: no such directory")
    path = os.path.join(run_dir, "config.yaml")
    if not os.path.isfile(path):
        raise ConfigError(f"resume={given!r}: this directory holds no cbdpi run (no config.yaml)")
    try:
        saved = OmegaConf.load(path)
    except Exception as err:
        raise ConfigError(f"resume={given!r}: config.yaml is unreadable ({str(err).splitlines()[0]})") from None
    for override in overrides:
        key = override.split("=", 1)[0].lstrip("+~")
        if key.startswith("hydra"):
            continue
        if key not in RESUME_OVERRIDES:
            allowed = ", ".join(RESUME_OVERRIDES[1:])
            raise ConfigError(f"{key}: cannot change when resuming (resume={given!r}); only {allowed} can")
        if key != "resume":
            OmegaConf.update(saved, key, OmegaConf.select(cfg, key), force_add=True)
    return saved
