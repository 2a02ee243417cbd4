"""The evaluation protocol: every evaluation of a run plays the same start states with the same
random draws, so an unchanged policy always gets the same return."""

import json
import subprocess
import sys

import pytest
import torch

from cbdpi.algo.actor import DiscriminatorActor, DiscriminatorNetwork
from cbdpi.builders import make_env
from cbdpi.evaluation import evaluate, evaluate_episodes
from conftest import TINY, ReachTargetEnv, compose_config, run_train, train_env


def _pendulum_and_random_looking_actor():
    cfg = compose_config(["env=Pendulum-v1"])
    env = make_env(cfg.env, seed=3, num_envs=1)
    network = DiscriminatorNetwork(3, 1, [16], zero_init_output=False)  # non-uniform pi
    return env, DiscriminatorActor(network, env.action_spec_unbatched, num_candidates=64)


def test_a_fixed_policy_gets_the_same_return_at_every_seeded_evaluation():
    env, actor = _pendulum_and_random_looking_actor()
    first = evaluate(env, actor, episodes=2, seed=10)
    evaluate(env, actor, episodes=3)  # the env's and torch's generators move on in between
    torch.rand(1000)
    assert evaluate(env, actor, episodes=2, seed=10) == first
    # without the fixed seed the next evaluation plays other start states
    assert evaluate(env, actor, episodes=2) != first
    assert evaluate(env, actor, episodes=2, seed=11) != first


def test_evaluated_episodes_report_their_length_and_whether_the_env_ended_them():
    env, actor = _pendulum_and_random_looking_actor()  # Pendulum: always cut by its 200-step limit
    played = evaluate_episodes(env, actor, episodes=2, seed=10)
    assert [(episode.length, episode.terminated) for episode in played] == [(200, False)] * 2
    assert evaluate(env, actor, episodes=2, seed=10) == (played[0].total + played[1].total) / 2
    assert [episode.length for episode in evaluate_episodes(env, actor, episodes=1, seed=10, max_steps=7)] == [7]
    reach = ReachTargetEnv()  # ends every episode itself, after one step
    one_step = DiscriminatorActor(DiscriminatorNetwork(2, 2, [8]), reach.action_spec, num_candidates=8)
    played = evaluate_episodes(reach, one_step, episodes=3, seed=0)
    assert [(episode.length, episode.terminated) for episode in played] == [(1, True)] * 3


def test_evaluation_leaves_trainings_random_stream_alone():
    env, actor = _pendulum_and_random_looking_actor()
    torch.manual_seed(5)
    expected = torch.rand(3)
    torch.manual_seed(5)
    evaluate(env, actor, episodes=1, seed=10)
    assert torch.equal(torch.rand(3), expected)


@pytest.mark.slow
def test_a_run_whose_actor_never_trains_evaluates_the_same_every_time(tmp_path):
    # actor_gradient_steps=0: the discriminator keeps its initial weights, so every evaluation
    # must return exactly the same, at frames 30, 60 and 90
    run_dir = tmp_path / "run"
    args = ["env=Pendulum-v1", *TINY, "collector.total_frames=90", "schedule.actor_gradient_steps=0"]
    result = run_train([*args, "eval.episodes=2", f"hydra.run.dir={run_dir}"], tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    returns = [r for _, r in json.loads((run_dir / "summary.json").read_text())["eval_returns"]]
    assert len(returns) == 3 and len(set(returns)) == 1, returns


def _evaluate_cli(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "cbdpi.evaluation", *map(str, args)],
        cwd=cwd,
        env=train_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.slow
@pytest.mark.parametrize("env", ["Pendulum-v1", "BipedalWalker-v3"])
def test_a_saved_run_evaluates_again_in_a_fresh_process_to_what_it_logged(tmp_path, env):
    # evaluated at frames 30, 60 and 90, checkpointed at 90: the checkpoint holds the policy of the
    # last evaluation. BipedalWalker's Box2D world carries state from episode to episode, so this
    # needs every evaluation in an env of its own and a new world per episode.
    run_dir = tmp_path / "run"
    # episodes cut at 150 steps: the Box2D world still carries state from one to the next
    args = [f"env={env}", *TINY, "collector.total_frames=90", "eval.episodes=2", "env.max_episode_steps=150"]
    args.append(f"hydra.run.dir={run_dir}")
    result = run_train(args, tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    logged = json.loads((run_dir / "summary.json").read_text())["eval_returns"]
    assert [frame for frame, _ in logged] == [30, 60, 90]
    result = _evaluate_cli(run_dir, cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    again = json.loads(result.stdout)
    assert again["frames"] == 90 and again["episodes"] == 2 and len(again["per_episode"]) == 2
    assert again["return"] == logged[-1][1]  # exactly: same start states, same draws
    # more episodes: the same first two, then more of the same fixed start states
    more = json.loads(_evaluate_cli(run_dir, "--episodes", 3, cwd=tmp_path).stdout)
    assert more["per_episode"][:2] == again["per_episode"] and len(more["per_episode"]) == 3


@pytest.mark.slow  # runs the script in subprocesses
def test_evaluating_what_is_not_a_saved_run_says_why_in_one_line(tmp_path):
    result = _evaluate_cli(tmp_path / "nowhere", cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines() == [
        f"cbdpi: error: '{tmp_path / 'nowhere'}': no config.yaml there: not a run directory"
    ]
    (tmp_path / "fresh").mkdir()
    (tmp_path / "fresh" / "config.yaml").write_text("seed: 0\n")
    result = _evaluate_cli(tmp_path / "fresh", cwd=tmp_path)
    assert result.returncode == 2 and "no checkpoint (checkpoints/LATEST is missing)" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    # a checkpoint beside a config.yaml that is not a run's: one line, not a traceback
    (tmp_path / "fresh" / "checkpoints" / "000000010").mkdir(parents=True)
    (tmp_path / "fresh" / "checkpoints" / "LATEST").write_text("000000010")
    result = _evaluate_cli(tmp_path / "fresh", cwd=tmp_path)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines() == [
        f"cbdpi: error: '{tmp_path / 'fresh'}': its config.yaml has no env, eval.episodes: not a cbdpi run's configuration"
    ]


def test_an_evaluation_leaves_the_global_generators_as_they_were(monkeypatch):
    # even where building its env draws from them: how often a run evaluates never changes its training
    import random

    import numpy as np

    import cbdpi.builders
    from cbdpi.checkpoint import rng_state
    from cbdpi.evaluation import evaluate_run_policy

    real_make_env = cbdpi.builders.make_env

    def make_env_that_draws(*args, **kwargs):
        torch.rand(3), np.random.rand(), random.random()
        return real_make_env(*args, **kwargs)

    monkeypatch.setattr(cbdpi.builders, "make_env", make_env_that_draws)
    cfg = compose_config(["env=Pendulum-v1", *TINY])
    _, actor = _pendulum_and_random_looking_actor()
    before = rng_state()
    [episode] = evaluate_run_policy(cfg, actor, 1)
    after = rng_state()
    assert episode.length == 200
    assert torch.equal(before["torch"], after["torch"])
    assert all(np.array_equal(a, b) for a, b in zip(before["numpy"], after["numpy"]))
    assert before["python"] == after["python"]
