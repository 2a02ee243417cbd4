"""cbdpi.probe on envs whose reward and ending rules are known from their definitions."""

import json

import pytest

from cbdpi import probe
from conftest import compose_config


def test_pendulum_rewards_lie_in_their_bounds_and_its_episodes_only_time_out():
    report = probe.probe_env(compose_config(["env=Pendulum-v1"]), steps=1000)
    # -(theta^2 + 0.1 thetadot^2 + 0.001 u^2), theta in [-pi, pi], |thetadot| <= 8, |u| <= 2
    assert -(3.1416**2 + 0.1 * 64 + 0.001 * 4) <= report["reward_min"] <= report["reward_p05"]
    assert report["reward_p05"] < report["reward_median"] < report["reward_p95"] <= report["reward_max"] <= 0
    assert report["reward_spread"] == pytest.approx(report["reward_p95"] - report["reward_p05"])
    assert report["episodes_ended"] == 5 and report["terminated_share"] == 0.0  # 1000 steps, 200 each
    assert report["episode_length_median"] == report["time_limit"] == 200
    assert (report["observation_dim"], report["action_dim"]) == (3, 1)


def test_a_bipedal_walker_that_falls_is_terminated_with_the_minus_100_penalty():
    report = probe.probe_env(compose_config(["env=BipedalWalker-v3"]), steps=600)
    assert report["episodes_ended"] >= 1 and report["terminated_share"] == 1.0  # random legs fall early
    assert report["terminal_rewards"] == [-100.0] and report["reward_min"] == -100.0
    assert report["reward_spread"] < 1  # the shaping of steps that end nothing is small next to the penalty


def test_a_bad_step_count_is_one_line(capsys):
    assert probe.main(["env=Pendulum-v1", "--steps", "0"]) == 2
    assert capsys.readouterr().err == "cbdpi: error: --steps=0: must be >= 1\n"
    assert probe.main(["env=Pendulum-v1", "--steps", "50"]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 50
