"""Whether a command line may start, continue or find finished the run in a directory, and the
configuration a continued run trains with, read without loading anything (free of torch). What
may differ between a run and its continuation is each setting's role (``cbdpi.config.Role``):
``ADJUSTABLE`` settings may change on resume; every other one is the run's for its life."""

from __future__ import annotations

import os
from collections.abc import Mapping

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from cbdpi.checkpoint_layout import checkpoint_frames, latest_checkpoint, no_checkpoint_error
from cbdpi.config import Role, adjustable_settings, omegaconf_error_message, setting_key, setting_role
from cbdpi.errors import ConfigError
from cbdpi.run_lock import check_not_in_flight


class RunFinished(Exception):
    """``resume=auto`` found a finished run in the directory: nothing to train (not an error)."""


def finished_frames(run_dir: str, total_frames: int) -> int | None:
    """The one rule of a finished run: its newest checkpoint holds ``total_frames`` or more
    (returned), else None (no checkpoint, or frames left to train)."""
    frames = checkpoint_frames(run_dir)
    return frames if frames is not None and frames >= total_frames else None


def check_fresh_run_dir(run_dir: str) -> None:
    """A new run must not start in the directory of another: its logs would be appended to that
    run's and its checkpoints mixed with them."""
    setting = f"hydra.run.dir={run_dir!r}"
    check_not_in_flight(run_dir, setting)
    if latest_checkpoint(run_dir) is not None:
        frames = checkpoint_frames(run_dir)
        at = f" at {frames} frames" if frames is not None else ""
        raise ConfigError(
            f"{setting}: a run with a checkpoint{at} is there; continue it with resume={run_dir}, "
            "or give the new run another directory"
        )


def check_resumable(run_dir: str, total_frames: int) -> None:
    """What ``resume=<run_dir>`` needs before anything is built: a checkpoint, no other process
    training the run, and frames left to train."""
    if latest_checkpoint(run_dir) is None:
        raise no_checkpoint_error(run_dir)
    check_not_in_flight(run_dir, f"resume={run_dir!r}")
    frames = finished_frames(run_dir, total_frames)
    if frames is not None:
        raise finished_error(run_dir, frames, total_frames)


def _load_saved_config(path: str, setting: str):
    try:
        return OmegaConf.load(path)
    except Exception as err:
        raise ConfigError(f"{setting}: {path} is unreadable ({str(err).splitlines()[0]})") from None


def resume_config(cfg: Mapping, run_dir: str, overrides: list[str]):
    """The configuration of the run in ``run_dir`` (its saved ``config.yaml``), with the command
    line's ``overrides`` applied where their settings are ``ADJUSTABLE``; a clear error otherwise.

    The saved values are merged onto ``cfg`` (the composed configuration, typed by the schema):
    they are type-checked, and a setting the run's version of cbdpi did not have yet takes the
    value it has now."""
    given = cfg.resume
    if not os.path.isdir(run_dir):
        raise ConfigError(f"resume={given!r}: no such directory")
    path = os.path.join(run_dir, "config.yaml")
    if not os.path.isfile(path):
        raise ConfigError(f"resume={given!r}: this directory holds no cbdpi run (no config.yaml)")
    saved = _load_saved_config(path, f"resume={given!r}")
    for override in overrides:
        if setting_role(override) != Role.ADJUSTABLE:
            allowed = ", ".join(s for s in adjustable_settings() if s != "resume")
            raise ConfigError(
                f"{setting_key(override)}: cannot change when resuming (resume={given!r}); only {allowed} can"
            )
    try:
        resumed = OmegaConf.merge(cfg, saved)
    except OmegaConfBaseException as err:
        raise ConfigError(f"resume={given!r}: its config.yaml does not fit ({omegaconf_error_message(err)})") from None
    for override in overrides:
        key = setting_key(override)
        if key != "resume" and not key.startswith("hydra"):
            OmegaConf.update(resumed, key, OmegaConf.select(cfg, key))
    return resumed


def flatten(node, prefix: str = "") -> dict:
    """A nested configuration (plain containers) as ``{"loss.rho": value, ...}``."""
    if isinstance(node, dict):
        flat = {}
        for key, value in node.items():
            flat.update(flatten(value, f"{prefix}{key}."))
        return flat
    return {prefix[:-1]: node}


def config_differences(saved: Mapping, cfg: Mapping) -> list[str]:
    """The settings where ``cfg`` differs from a run's ``saved`` configuration, as
    ``setting=<asked> (run: <saved>)``, leaving out the ``ADJUSTABLE`` ones and settings the saved
    run's version of cbdpi did not have."""
    old = flatten(OmegaConf.to_container(saved, resolve=True))
    new = flatten(OmegaConf.to_container(cfg, resolve=True))
    differences = []
    for key in sorted(old.keys() & new.keys()):
        if old[key] == new[key] or setting_role(key) == Role.ADJUSTABLE:
            continue
        if key == "label" and new[key] is None:  # not given: derived from the settings compared here
            continue
        differences.append(f"{key}={new[key]!r} (run: {old[key]!r})")
    return differences


def saved_label(run_dir: str) -> str | None:
    """The label the run in ``run_dir`` was saved with (its ``config.yaml``)."""
    return OmegaConf.select(OmegaConf.load(os.path.join(run_dir, "config.yaml")), "label", default=None)


def auto_resume_config(cfg: Mapping, run_dir: str) -> tuple[DictConfig, bool]:
    """``resume=auto`` in ``run_dir``: the configuration to train and whether it continues a run
    (a directory without a checkpoint starts one). Raises ``RunFinished`` for a finished run,
    ``ConfigError`` naming every setting that differs from the run in the directory."""
    check_not_in_flight(run_dir, f"resume=auto ({run_dir})")
    if latest_checkpoint(run_dir) is None:
        return cfg, False
    saved = _load_saved_config(os.path.join(run_dir, "config.yaml"), "resume=auto")
    differences = config_differences(saved, cfg)
    if differences:
        raise ConfigError(
            f"resume=auto: the run in {run_dir} has other settings: {'; '.join(differences)}; "
            f"give this configuration another directory, or continue that run with resume={run_dir}"
        )
    total = OmegaConf.select(cfg, "collector.total_frames")
    frames = finished_frames(run_dir, total)
    if frames is not None:
        raise RunFinished(
            f"{run_dir}: finished ({frames} of {total} frames), nothing to train; "
            "pass collector.total_frames=<more> to extend it"
        )
    return cfg, True


def finished_error(run_dir: str, frames: int, total_frames: int) -> ConfigError:
    return ConfigError(
        f"resume={run_dir!r}: this run already finished ({frames} of {total_frames} frames); "
        "pass collector.total_frames=<more> to extend it"
    )


def continue_command(cfg: Mapping, run_dir: str) -> str:
    """What continues a stopped run."""
    return "the same command" if cfg.resume == "auto" else f"python train.py resume={run_dir}"
