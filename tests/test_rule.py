"""The rule for a new env (cbdpi/rule.py): its values by hand, on each env file, on a Gymnasium id
with no env file, beside the paper's settings, and bad input."""

import json

import pytest
from omegaconf import OmegaConf

from cbdpi import rule
from cbdpi.rule import RULED, derived_settings
from conftest import ROOT, TINY, compose_config, run_train

ENV_FILES = sorted(p.stem for p in (ROOT / "conf" / "env").glob("*.yaml"))
NEEDS = {"InvertedPendulum-v5": "mujoco", "Hopper-v5": "mujoco", "Swimmer-v5": "mujoco", "cheetah-run": "dm_control"}


def test_rho_is_two_and_a_half_reward_spreads_and_never_below_the_papers_4():
    rho = RULED["loss.rho"].value
    assert rho({"reward_spread": 10.79}) == 27.0  # Pendulum-v1's random play: p95 - p5 = 10.79
    assert rho({"reward_spread": 40.0}) == 100.0
    assert rho({"reward_spread": 0.34}) == 4.0  # BipedalWalker-v3: the paper's 4
    assert rho({"reward_spread": 0.0}) == 4.0  # InvertedPendulum-v5: +1 a step whatever the action
    assert rho({"reward_spread": 1.234567}) == 4.0 and rho({"reward_spread": 2.0123}) == 5.0  # 2 digits


@pytest.mark.parametrize("env_file", ENV_FILES)
def test_each_env_file_gets_the_rules_rho_unless_it_gives_its_own(env_file):
    if env_file in NEEDS:
        pytest.importorskip(NEEDS[env_file])
    cfg = compose_config([f"env={env_file}"])
    own = OmegaConf.load(ROOT / "conf" / "env" / f"{env_file}.yaml")
    given = OmegaConf.select(own, "loss.rho")
    derived = derived_settings(cfg)["loss.rho"]
    spread = derived["facts"]["reward_spread"]
    assert derived["value"] == max(4.0, float(f"{2.5 * spread:.2g}"))
    assert derived["in_use"] is (given is None)
    assert cfg.loss.rho == (derived["value"] if given is None else given)
    # what the head needs on every env: a range that holds one step's reward differences
    assert derived["value"] >= 2 * spread


def test_a_gymnasium_id_without_an_env_file_trains_with_the_rules_settings(tmp_path):
    # the default env file is BipedalWalker-v3's; env.name= swaps the env, and the rule follows it
    args = ["env.name=Pendulum-v1", *TINY, f"hydra.run.dir={tmp_path / 'run'}"]
    result = run_train(args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-2000:]
    saved = OmegaConf.load(tmp_path / "run" / "config.yaml")
    assert saved.env.name == "Pendulum-v1" and saved.loss.rho == 27.0  # not BipedalWalker's 4
    log = (tmp_path / "run" / "train.log").read_text()
    (line,) = [line for line in log.splitlines() if " - rule for the env (cbdpi/rule.py, conf/rule.yaml): " in line]
    assert "loss.rho=27.0 (reward_spread 10.8)" in line.split(": ", 1)[1].split("; ")


def test_the_papers_settings_are_one_override_away_on_any_env():
    cfg = compose_config(["env=Pendulum-v1", "+experiment=paper"])
    assert cfg.env.name == "Pendulum-v1"
    assert (cfg.loss.rho, cfg.critics, cfg.replay_buffer.batch_size, cfg.loss.alpha) == (4.0, 16, 512, 0.1)
    assert (cfg.optim.critic_lr, cfg.optim.actor_lr, cfg.actor.num_candidates) == (1e-4, 1e-4, 4096)
    assert derived_settings(cfg)["loss.rho"]["in_use"] is False  # given, so not probed into the run


def test_the_rule_names_the_setting_it_derives_when_the_env_cannot_be_probed(monkeypatch, capsys):
    def broken(cfg, *args, **kwargs):
        raise RuntimeError("simulator crashed")

    monkeypatch.setattr("cbdpi.probe.probe_env", broken)
    rule._facts.cache_clear()
    try:
        assert rule.main(["env.name=Pendulum-v1"]) == 2
    finally:
        rule._facts.cache_clear()
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("cbdpi: error: env.name=Pendulum-v1: the rule (cbdpi/rule.py) probes the env")
    assert "simulator crashed" in line and "loss.rho" in line and "+experiment=paper" in line


def test_python_m_cbdpi_rule_reports_the_facts_and_what_the_configuration_takes(capsys):
    assert rule.main(["env=Pendulum-v1", "loss.rho=40"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["env"] == "Pendulum-v1" and report["facts"]["time_limit"] == 200
    rho = report["settings"]["loss.rho"]
    assert (rho["value"], rho["configured"], rho["in_use"]) == (27.0, 40.0, False)  # a value given wins


# (env file, setting): an env file's own value of a setting the rule gives, kept until the studies
# complete the rule (docs/rule.md: the files give way to it where the studies show it matches them)
KEPT_BEFORE_THE_RULE_IS_FIXED = {
    ("Pendulum-v1", "loss.rho"),  # 40, where the rule gives 27: the env file's runs in docs/results.md
    ("LunarLanderContinuous-v3", "loss.rho"),  # 4, where the rule gives 17
    ("MountainCarContinuous-v0", "loss.rho"),  # 4, the rule's value too
}


def test_the_env_files_give_only_what_the_rule_does_not_unless_listed_with_their_reason():
    given = set()
    for env_file in ENV_FILES:
        own = OmegaConf.load(ROOT / "conf" / "env" / f"{env_file}.yaml")
        given |= {(env_file, setting) for setting in RULED if OmegaConf.select(own, setting) is not None}
    assert given == KEPT_BEFORE_THE_RULE_IS_FIXED
