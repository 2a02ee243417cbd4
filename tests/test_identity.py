"""What defines an experiment is declared once, as each schema field's role
(``cbdpi.config.Role``): a walk over every setting of the schema checks that resuming, ``resume=auto``
and the analysis's labels and setting digests all read it alike."""

from __future__ import annotations

import typing

import pytest
from omegaconf import OmegaConf

from cbdpi.config import Config, Role, setting_role, without_none
from cbdpi.errors import ConfigError
from cbdpi.labels import run_label
from cbdpi.resume import config_differences, resume_config
from conftest import compose_config


def schema_settings(node=Config, prefix: str = "") -> list[str]:
    """Every leaf setting of the schema, the baselines' sections included."""
    found = []
    for name, annotation in typing.get_type_hints(node).items():
        inner = without_none(annotation)
        if hasattr(inner, "__dataclass_fields__"):
            found += schema_settings(inner, f"{prefix}{name}.")
        else:
            found.append(prefix + name)
    return found


SETTINGS = schema_settings()


def nested(setting: str, value) -> dict:
    for part in reversed(setting.split(".")):
        value = {part: value}
    return value


def test_the_walk_covers_the_schema_and_every_role_is_used():
    assert {"loss.rho", "seed", "collector.total_frames", "logger.wandb.group", "sac.lr"} <= set(SETTINGS)
    assert {setting_role(s) for s in SETTINGS} == set(Role)
    # the settings the roles exist for
    assert setting_role("seed") == setting_role("label") == Role.FIXED
    for adjustable in ("collector.total_frames", "threads", "compile", "device", "eval.episodes", "logger.backend"):
        assert setting_role(adjustable) == Role.ADJUSTABLE
    for experiment in ("critics", "loss.rho", "env.name", "collector.frames_per_batch", "precision", "sac.lr"):
        assert setting_role(experiment) == Role.EXPERIMENT


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    cfg = compose_config(["env=Pendulum-v1"])
    OmegaConf.save(cfg, run_dir / "config.yaml")
    return cfg, str(run_dir)


@pytest.mark.parametrize("setting", SETTINGS)
def test_resume_auto_and_labels_agree_with_the_settings_role(setting, saved_run):
    role = setting_role(setting)
    cfg, run_dir = saved_run
    # resume=<dir>: only an adjustable setting may be given
    value = OmegaConf.select(cfg, setting, default=None)
    override = f"{setting}={'null' if value is None else value}"
    resumed = OmegaConf.merge(cfg, {"resume": run_dir})
    if role == Role.ADJUSTABLE:
        resume_config(resumed, run_dir, [override])
    else:
        with pytest.raises(ConfigError, match="cannot change when resuming"):
            resume_config(resumed, run_dir, [override])
    # resume=auto: a run of other settings is another run, unless only adjustable ones differ
    differences = config_differences(OmegaConf.create(nested(setting, "a")), OmegaConf.create(nested(setting, "b")))
    assert bool(differences) == (role != Role.ADJUSTABLE), differences
    # the label: only what defines the experiment (the algo leads the label itself)
    in_label = run_label("cbdpi", [f"{setting}=b"]) != "cbdpi"
    assert in_label == (role == Role.EXPERIMENT and setting != "algo")


def test_the_analysis_digest_changes_with_what_defines_the_experiment_only():
    pytest.importorskip("pandas")
    from cbdpi.analysis.runs import _setting

    base = compose_config(["env=Pendulum-v1"])
    digest = _setting(base)
    for setting, value in [("critics", 3), ("loss.rho", 2.5), ("env.max_episode_steps", 99)]:
        assert _setting(OmegaConf.merge(base, nested(setting, value))) != digest, setting
    for setting, value in [("seed", 7), ("label", "x"), ("eval.episodes", 3), ("device", "cpu"), ("threads", 2)]:
        assert _setting(OmegaConf.merge(base, nested(setting, value))) == digest, setting
