"""``train.py``'s command line checked before Hydra creates anything (and before torch loads):
each job's configuration composed with Hydra's Compose API and typed by the schema, its ranges
checked, and for ``resume=`` the run it names; each failure one ``ConfigError`` line."""

from __future__ import annotations

import itertools
import os

from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from cbdpi.config import omegaconf_error_message, schema_type, validate_config, without_none
from cbdpi.errors import ConfigError
from cbdpi.run_dir import auto_resume_config, check_fresh_run_dir, check_resumable, resume_config


def check_command_line(argv: list[str], config_dir: str, config_name: str = "config") -> None:
    """Everything about train.py's command line that can be checked without building anything,
    checked before Hydra creates a directory: the configuration of each job is composed with the
    Compose API, so OmegaConf rejects values of the wrong type against the schema; then the
    ranges (``validate_config``) and, for ``resume=``, the run it names (``resume_config``, and
    that it has a checkpoint and frames left). A ``ConfigError`` names the first setting at fault.

    Only errors about values are reported here; anything else (an unknown config group option, a
    malformed override, ``--cfg``/``--help``, ``-cp``/``-cd``) is left to Hydra itself."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    args, _ = _hydra_flags().parse_known_args(argv)
    informational = args.help or args.hydra_help or args.cfg or args.info or args.shell_completion
    if informational or args.experimental_rerun or args.config_path or args.config_dir:
        return
    try:
        overrides = OverridesParser.create().parse_overrides(args.overrides)
    except HydraException:  # a malformed override, or another sweeper's syntax: Hydra says which
        return
    if args.multirun and "hydra.sweeper.seeds" in (given := command_line_values(args.overrides)):
        from cbdpi.study import check_seeds

        check_seeds(given["hydra.sweeper.seeds"])  # a study's seeds: checked before the sweeper starts
    jobs = _sweep_jobs(overrides) if args.multirun else [args.overrides]
    with initialize_config_dir(config_dir=config_dir, version_base="1.3", job_name="train"):
        for job in jobs:
            _check_job(compose, config_name, job, single_run=not args.multirun)


def _hydra_flags():
    """The flags of ``@hydra.main``'s command line that decide whether train.py's check applies
    (Hydra's own parser is not public API; unknown flags are left for Hydra to judge)."""
    import argparse

    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("overrides", nargs="*")
    for flags in (("--help", "-h"), ("--hydra-help",), ("--resolve",), ("--multirun", "-m")):
        parser.add_argument(*flags, action="store_true")
    parser.add_argument("--cfg", "-c")
    parser.add_argument("--package", "-p")
    parser.add_argument("--info", "-i", nargs="?", const="all")
    parser.add_argument("--shell-completion", "-sc", action="store_true")
    for flags in (("--config-path", "-cp"), ("--config-name", "-cn"), ("--config-dir", "-cd")):
        parser.add_argument(*flags)
    parser.add_argument("--experimental-rerun")
    return parser


def _sweep_jobs(overrides) -> list[list[str]]:
    """Each job's overrides of a basic sweep: the cross product of the sweep overrides' values
    (``critics=1,2 seed=0,1``: four jobs), as Hydra's basic sweeper forms them."""
    choices = []
    for override in overrides:
        if override.is_sweep_override():
            key = override.get_key_element()
            choices.append([f"{key}={value}" for value in override.sweep_string_iterator()])
        else:
            choices.append([override.input_line])
    return [list(job) for job in itertools.product(*choices)]


def command_line_values(overrides: list[str]) -> dict:
    """What each override sets, by setting, as Hydra parses it (``compile=no`` -> ``"no"``)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return {o.key_or_group: o.value() for o in OverridesParser.create().parse_overrides(overrides)}


def compose_checked(compose, config_name: str, overrides: list[str]) -> DictConfig:
    """The configuration ``overrides`` compose to (``compose``: Hydra's Compose API, called inside
    its initialise context), typed by the schema on the way: a value of the wrong type, or a bool
    given as anything but true/false, is a ``ConfigError`` naming the setting. Errors that are not
    about a value (a malformed override, an unknown config group option) stay ``HydraException``s:
    the caller decides whether Hydra reports them or it stops."""
    from hydra.core.override_parser.types import Sweep
    from hydra.errors import HydraException

    given = command_line_values(overrides)
    for setting, value in given.items():
        # OmegaConf reads "no", "off", "0" or 0 as false: on the command line, only true/false mean a
        # bool. (A sweep, where no sweep is run, is Hydra's to refuse: compose says so.)
        if without_none(schema_type(setting)) is bool and not isinstance(value, bool | Sweep):
            raise ConfigError(f"{setting}={value!r}: must be true or false")
    _check_group_choices(given)
    try:
        return compose(config_name, overrides=overrides)
    except (HydraException, OmegaConfBaseException) as err:
        cause = err if isinstance(err, OmegaConfBaseException) else err.__cause__
        if isinstance(cause, OmegaConfBaseException):
            raise ConfigError(omegaconf_error_message(cause, given)) from None
        raise


def _check_group_choices(given: dict) -> None:
    """A config group (``env``, ``algo``) takes the name of one of its files: Hydra stops with a
    ValueError on a number (``algo=-1``)."""
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.types import Sweep

    loader = GlobalHydra.instance().config_loader()
    groups = set(loader.list_groups(""))
    for setting, value in given.items():
        if setting in groups and not isinstance(value, str | list | Sweep):
            options = ", ".join(loader.get_group_options(setting))
            raise ConfigError(f"{setting}={value!r}: must be one of {options} (conf/{setting}/)")


def _check_job(compose, config_name: str, overrides: list[str], single_run: bool = True) -> None:
    from hydra.errors import HydraException

    try:
        cfg = compose_checked(compose, config_name, overrides)
    except HydraException:
        return  # not about a value (e.g. an unknown env=...): Hydra reports it when it composes
    if cfg.resume == "auto":
        validate_config(cfg)
        if single_run and (run_dir := command_line_values(overrides).get("hydra.run.dir")) is not None:
            auto_resume_config(cfg, os.path.abspath(str(run_dir)))  # may raise RunFinished: nothing to do
    elif cfg.resume is not None:
        run_dir = os.path.abspath(cfg.resume)
        cfg = resume_config(cfg, run_dir, overrides)
        check_resumable(run_dir, cfg.collector.total_frames)
    elif single_run and (run_dir := command_line_values(overrides).get("hydra.run.dir")) is not None:
        check_fresh_run_dir(os.path.abspath(str(run_dir)))
    validate_config(cfg)
