"""``train.py``'s command line checked before Hydra creates anything: each job's configuration
composed with Hydra's Compose API and typed by the schema (before torch loads), its ranges
checked, for ``resume=`` the run it names, then what building the run would refuse (the env, the
device, the room for the buffer); each failure one ``ConfigError`` line. The one place bad input
is refused: what passes here, Hydra starts, and a run refused later (a continuation's unreadable
checkpoint) leaves nothing behind either, since a continuation's record is written by the run once
it is built (``cbdpi.hydra_record``)."""

from __future__ import annotations

import os

from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from cbdpi.config import omegaconf_error_message, schema_type, validate_config, without_none
from cbdpi.errors import ConfigError
from cbdpi.hydra_internals import parse_flags, sweep_jobs
from cbdpi.resume import auto_resume_config, check_fresh_run_dir, check_resumable, resume_config


def check_command_line(argv: list[str], config_dir: str, config_name: str = "config") -> None:
    """Everything about train.py's command line that can be checked without building anything,
    checked before Hydra creates a directory: the configuration of each job is composed with the
    Compose API, so OmegaConf rejects values of the wrong type against the schema; then the
    ranges (``validate_config``), for ``resume=`` the run it names (``resume_config``, and that it
    has a checkpoint and frames left), and what building would refuse (``check_buildable``, once
    per distinct env of a sweep). A ``ConfigError`` names the first setting at fault.

    Only errors about values are reported here; anything else (an unknown config group option, a
    malformed override, ``--cfg``/``--help``, ``-cp``/``-cd``) is left to Hydra itself."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    args = parse_flags(argv)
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
    jobs = sweep_jobs(overrides) if args.multirun else [args.overrides]
    with initialize_config_dir(config_dir=config_dir, version_base="1.3", job_name="train"):
        configs = [_check_job(compose, config_name, job, single_run=not args.multirun) for job in jobs]
    _check_buildable([cfg for cfg in configs if cfg is not None])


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


def _check_job(compose, config_name: str, overrides: list[str], single_run: bool = True) -> DictConfig | None:
    """The job's configuration, checked (None where Hydra is to report what is wrong)."""
    from hydra.errors import HydraException

    try:
        cfg = compose_checked(compose, config_name, overrides)
    except HydraException:
        return None  # not about a value (e.g. an unknown env=...): Hydra reports it when it composes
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
    return cfg


def _check_buildable(configs: list[DictConfig]) -> None:
    from omegaconf import OmegaConf

    from cbdpi.builders import check_buildable  # torch loads here: every value has been checked

    checked = set()
    for cfg in configs:
        # what the checks read: a sweep over seeds (or anything else) builds its env once
        key = OmegaConf.to_yaml(OmegaConf.masked_copy(cfg, ["env", "device", "replay_buffer"]))
        if key not in checked:
            check_buildable(cfg)
            checked.add(key)
