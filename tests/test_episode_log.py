"""One row per ended training episode: what ``Run.step`` writes for a forged batch, how each
episode ended (``cbdpi.endings``), the rewind on resume, and Gymnasium's BipedalWalker falls."""

from __future__ import annotations

import csv
from types import SimpleNamespace

import gymnasium
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from cbdpi import endings
from cbdpi.analysis.report import falls_after
from cbdpi.analysis.runs import load_run
from cbdpi.counters import RunCounters
from cbdpi.episode_log import EPISODES_FILE, EpisodeLog
from cbdpi.log_files import rewind_csv_logs
from cbdpi.run import Run

WALKER = "BipedalWalker-v3"


def walker_batch(frames: int = 10) -> TensorDict:
    """A collector batch of one env and ``frames`` steps that ends three episodes: at time index
    2 a fall (terminated, the final reward -100), at 5 the far end (terminated, no penalty), at 9
    the 1600-step time limit (truncated)."""
    done, terminated = torch.zeros(frames, 1, dtype=torch.bool), torch.zeros(frames, 1, dtype=torch.bool)
    reward, episode_reward = torch.full((frames, 1), 0.5), torch.zeros(frames, 1)
    step_count = torch.arange(1, frames + 1).unsqueeze(-1)
    for t, term, last, total, length in (
        (2, True, -100.0, -112.5, 80),
        (5, True, 1.2, 301.0, 1210),
        (9, False, -0.1, -40.0, 1600),
    ):
        done[t], terminated[t], reward[t], episode_reward[t], step_count[t] = True, term, last, total, length
    nxt = {"done": done, "terminated": terminated, "truncated": done & ~terminated, "reward": reward}
    nxt |= {"episode_reward": episode_reward, "step_count": step_count}
    return TensorDict({"next": TensorDict(nxt, [frames])}, [frames])


def stand_in_run(path, frames_before: int = 100):
    """What ``Run.step`` reads of a run, with the episode log as its one hook; learning not begun."""
    cfg = OmegaConf.create({"env": {"name": WALKER}, "schedule": {"updates_per_batch": 1}})
    return SimpleNamespace(
        cfg=cfg,
        replay_buffer=SimpleNamespace(extend=lambda data: None),
        counters=RunCounters(frames=frames_before),
        learning=False,
        hooks=[EpisodeLog(str(path))],
        start=lambda: None,
    )


def test_a_batch_with_a_fall_the_far_end_and_the_time_limit_logs_three_rows_and_one_fall(tmp_path):
    path = tmp_path / "cbdpi_BipedalWalker-v3" / EPISODES_FILE
    run = stand_in_run(path)
    metrics = Run.step(run, walker_batch())
    with open(path) as f:
        rows = list(csv.DictReader(f))
    # 100 frames before the batch: time index t ends at env step 100 + t + 1
    assert [int(r["step"]) for r in rows] == [103, 106, 110]
    assert [r["ending"] for r in rows] == ["fall", "far end", "time limit"]
    assert [int(r["terminated"]) for r in rows] == [1, 1, 0]
    assert [int(r["length"]) for r in rows] == [80, 1210, 1600]
    assert [float(r["return"]) for r in rows] == [-112.5, 301.0, -40.0]
    falls = [r for r in rows if r["ending"] in endings.fall_endings(WALKER)]
    assert len(falls) == 1
    # the logger's scalars: the means over the batch's three episodes
    assert metrics["train/episodes_ended"] == 3 and metrics["train/episode_terminated"] == 2 / 3
    assert run.counters.frames == 110 and run.counters.last_return == (-112.5 + 301.0 - 40.0) / 3
    # read back by the analysis, as a run directory: one fall of three episodes
    (tmp_path / "config.yaml").write_text(f"algo: cbdpi\nseed: 0\nenv: {{name: {WALKER}}}\n")
    (tmp_path / "summary.json").write_text('{"eval_returns": [[110, -50.0]], "frames": 110}')
    read = load_run(tmp_path)
    assert read.episodes_source == "episodes.csv" and read.episodes["fell"].tolist() == [1.0, 0.0, 0.0]
    assert falls_after([read], 0) == (1, 3, 1)  # (falls, episodes, seeds)
    Run.step(run, walker_batch())  # the next batch appends its three episodes under the one header
    with open(path) as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [103, 106, 110, 113, 116, 120]
    assert [r["ending"] for r in rows] == ["fall", "far end", "time limit"] * 2


def test_episodes_of_batched_envs_end_at_the_env_step_of_their_time_index(tmp_path):
    # 2 envs x 5 steps: both step together, so time index t is env step frames + 2 (t + 1)
    done = torch.zeros(2, 5, 1, dtype=torch.bool)
    done[0, 1] = done[1, 4] = True
    nxt = {"done": done, "terminated": done.clone(), "reward": torch.where(done, -100.0, 0.0)}
    nxt |= {"episode_reward": torch.zeros(2, 5, 1), "step_count": torch.ones(2, 5, 1, dtype=torch.long)}
    data = TensorDict({"next": TensorDict(nxt, [2, 5])}, [2, 5])
    run = stand_in_run(tmp_path / EPISODES_FILE, frames_before=20)
    Run.step(run, data)
    assert [e["step"] for e in run.ended_episodes] == [24, 30]
    assert run.counters.frames == 30


def test_each_env_names_its_endings_and_an_unknown_env_has_no_falls():
    assert endings.ending("LunarLanderContinuous-v3", True, -100.0) == "crash"
    assert endings.ending("LunarLanderContinuous-v3", True, 100.0) == "landed"
    assert endings.ending("InvertedPendulum-v5", True, 1.0) == "fall"
    assert endings.ending("MountainCarContinuous-v0", True, 95.0) == "goal"
    assert not endings.has_falls("MountainCarContinuous-v0") and not endings.has_falls("Pendulum-v1")
    assert endings.ending("Hopper-v5", True, 0.4) == "fall" and endings.has_falls("Hopper-v5")
    assert not endings.has_falls("Swimmer-v5")
    assert endings.ending("Walker2d-v5", True, -100.0) == "terminated" and not endings.has_falls("Walker2d-v5")
    assert endings.ending(WALKER, False, -100.0) == "time limit"


def test_a_resumed_run_keeps_each_episode_once(tmp_path):
    log_dir = tmp_path / "cbdpi_BipedalWalker-v3"
    log_dir.mkdir()
    # rows past the checkpoint at frame 106, the last one half written when the process died
    (log_dir / EPISODES_FILE).write_text(
        "step,return,length,terminated,ending\n103,-1.0,3,1,fall\n106,2.0,3,1,far end\n110,-4.0,4,0,time limit\n12"
    )
    rewind_csv_logs(str(log_dir), 106)
    assert (log_dir / EPISODES_FILE).read_text().splitlines()[1:] == ["103,-1.0,3,1,fall", "106,2.0,3,1,far end"]


def test_gymnasiums_walker_falls_at_exactly_minus_100_with_an_empty_info():
    env = gymnasium.make(WALKER)
    env.action_space.seed(0)
    env.reset(seed=0)
    fell = False
    for _ in range(3000):  # random torques topple the walker within a few hundred steps
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        if terminated:
            assert info == {} and reward == -100.0
            fell = endings.ending(WALKER, True, reward) == "fall"
            break
        if truncated:
            env.reset()
    env.close()
    assert fell
