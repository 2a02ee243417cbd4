"""The run's hooks, each alone with a stand-in run: when they act, what they write, the progress
line's ETA and its at-least-once-a-minute line, and what each counts and a checkpoint saves."""

from __future__ import annotations

import logging
import math
from types import SimpleNamespace

import pytest
import torch

from cbdpi import hooks
from cbdpi.counters import RunCounters, TrainingClock, learning_begun
from cbdpi.hooks import Checkpoints, Evaluation, Progress, ScalarLogger, TrainScalars, due
from cbdpi.run import _hook_states_of_older_layout


class FakeClock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


@pytest.fixture
def clock(monkeypatch):
    fake = FakeClock()
    monkeypatch.setattr(hooks.time, "perf_counter", fake)
    monkeypatch.setattr("cbdpi.counters.time.perf_counter", fake)
    return fake


def stand_in_run(frames=0, updates=0, learning=True):
    return SimpleNamespace(
        counters=RunCounters(frames=frames),
        updater=SimpleNamespace(num_updates=updates),
        clock=TrainingClock(frames, 0.0),
        learning=learning,
        batch_frames=1,
        update_metrics={"loss_critic": torch.tensor(0.5)},
        interrupted=False,
        failure=None,
        resumed_from=None,
    )


def test_due_is_true_for_the_batch_that_crosses_a_multiple_of_the_interval():
    assert [f for f in range(1, 13) if due(f, 1, 5)] == [5, 10]
    assert [f for f in range(4, 25, 4) if due(f, 4, 10)] == [12, 20]  # batches of 4 cross 10 and 20
    assert not any(due(f, 1, 0) for f in range(1, 20))  # 0: never


def test_progress_eta_is_the_rate_since_updates_began_and_a_line_comes_every_minute(clock, caplog):
    run = stand_in_run()
    progress = Progress(total_frames=10_000, interval=1000, compiled=False)
    progress.on_start(run)
    caplog.set_level(logging.INFO, logger="cbdpi")
    for frame in range(1, 1001):  # the warm-up: 1000 random frames in 10 s
        clock.now += 0.01
        run.counters.frames = frame
        progress.after_batch(run, {})
    assert "ETA n/a" in caplog.records[-1].getMessage()  # no learning yet: no rate to go by
    progress.before_updates(run)
    clock.now += 30.0  # the first update (compiling)
    progress.after_updates(run)
    assert caplog.records[-1].getMessage() == "first update done in 30.0 s"
    caplog.clear()
    for frame in range(1001, 1201):  # learning: one frame a second, under log_interval frames
        clock.now += 1.0
        run.counters.frames = frame
        progress.after_batch(run, {})
    lines = [r.getMessage() for r in caplog.records]
    # 200 s without reaching 1000 frames: a line at least once a minute (the last was at frame
    # 1000, 30 s of compiling before frame 1001)
    assert [line.split()[1] for line in lines] == ["1030/10000", "1090/10000", "1150/10000"]
    # 8850 frames left at one frame a second since updates began (not the warm-up's 100 a second)
    assert lines[-1].endswith("ETA 2:27:30")
    progress.close()


def test_train_scalars_wait_for_learning_and_the_log_interval(clock):
    run = stand_in_run(frames=50, updates=0, learning=False)
    scalars = TrainScalars(interval=100)
    metrics = {}
    scalars.after_batch(run, metrics)
    assert metrics == {}  # still warming up
    run.learning, run.counters.frames, run.updater.num_updates = True, 100, 10
    clock.now += 5.0
    scalars.after_batch(run, metrics)
    assert metrics["train/loss_critic"] == 0.5 and metrics["train/updates"] == 10
    assert metrics["perf/env_steps_per_s"] == pytest.approx(50 / 5.0) and scalars.state_dict() == {"last_log": 100}
    metrics = {}
    run.counters.frames = 150
    scalars.after_batch(run, metrics)
    assert metrics == {}  # 50 frames since the last: not yet
    continued = TrainScalars(interval=100)
    continued.load_state_dict(scalars.state_dict())
    continued.after_batch(run, metrics)
    assert metrics == {}  # a continued run counts from the checkpoint's last log, not from 0


def test_evaluation_on_its_interval_and_at_the_end_unless_just_done(monkeypatch):
    calls = []

    def fake_evaluate(self, run):
        calls.append(run.counters.frames)
        self.returns.append([run.counters.frames, -1.0])
        return {"eval/return": -1.0}

    monkeypatch.setattr(Evaluation, "evaluate", fake_evaluate)
    run, evaluation = stand_in_run(), Evaluation(interval=3, episodes=1)
    for frame in range(1, 8):
        run.counters.frames = frame
        evaluation.after_batch(run, {})
    end = {}
    evaluation.at_end(run, end)  # frame 7: last evaluated at 6
    assert calls == [3, 6, 7] and end == {"eval/return": -1.0}
    evaluation.at_end(run, {})
    assert calls == [3, 6, 7]  # evaluated at this frame already
    run.counters.frames, run.interrupted = 8, True
    evaluation.at_end(run, {})
    assert calls == [3, 6, 7]  # a stopped run is not evaluated on the way out
    run.interrupted, run.failure = False, RuntimeError("a NaN")
    evaluation.at_end(run, {})
    assert calls == [3, 6, 7]  # nor a failed one
    continued = Evaluation(interval=3, episodes=1)
    continued.load_state_dict(evaluation.state_dict())
    assert continued.returns == [[3, -1.0], [6, -1.0], [7, -1.0]] and continued.last == -1.0
    assert math.isnan(Evaluation(interval=3, episodes=1).last)


def test_checkpoints_on_their_interval_and_once_at_the_end(monkeypatch):
    saved = []
    monkeypatch.setattr(
        "cbdpi.hooks.save_checkpoint", lambda run_dir, state, buffer, keep: saved.append(state["frames"])
    )
    run, evaluation = stand_in_run(), Evaluation(interval=0, episodes=1)
    checkpoints = Checkpoints(interval=4, evaluation=evaluation)
    run.run_dir, run.replay_buffer = None, None
    run.state_dict = lambda: {"frames": run.counters.frames}
    for frame in range(1, 9):
        run.counters.frames = frame
        checkpoints.after_batch(run, {})
    checkpoints.at_end(run, {})
    assert saved == [4, 8]  # not twice for frame 8
    evaluation.returns.append([8, 1.0])  # the final evaluation, after the save at 8
    checkpoints.at_end(run, {})
    assert saved == [4, 8, 8]  # it changed the run's state: saved again
    checkpoints.at_end(run, {})
    assert saved == [4, 8, 8]


def test_the_logger_opens_at_the_start_and_writes_each_scalar_at_the_run_frame():
    written, opened = [], []
    logger = SimpleNamespace(log_scalar=lambda key, value, step: written.append((key, value, step)))
    run = stand_in_run(frames=42)
    scalar_logger = ScalarLogger(lambda wandb_id, resume_frames: opened.append((wandb_id, resume_frames)) or logger)
    scalar_logger.load_state_dict({"wandb_id": "abc"})
    run.resumed_from = 40
    scalar_logger.on_start(run)
    assert opened == [("abc", 40)]  # a continued run's logger goes on with its wandb run, from its checkpoint
    scalar_logger.after_batch(run, {"eval/return": 3.0, "train/updates": 7})
    assert written == [("eval/return", 3.0, 42), ("train/updates", 7, 42)]
    nothing = ScalarLogger(lambda wandb_id, resume_frames: None)  # logger.backend=none: nothing to write to
    nothing.on_start(run)
    nothing.after_batch(run, {"eval/return": 3.0})


def test_counters_round_trip_and_a_checkpoint_of_an_older_layout_gives_each_hook_its_count():
    counters = RunCounters(frames=5, last_return=-3.0, seconds=1.5)
    assert RunCounters.from_state_dict(counters.state_dict()) == counters
    older = {"frames": 9, "last_log": 8, "last_return": -1.0, "last_eval": -2.0, "eval_returns": [[9, -2.0]]}
    restored = RunCounters.from_state_dict({**older, "seconds": 3.0, "wandb_id": "abc"})
    assert (restored.frames, restored.last_return, restored.seconds) == (9, -1.0, 3.0)
    states = _hook_states_of_older_layout({**older, "wandb_id": "abc"})
    assert states == {
        "train_scalars": {"last_log": 8},
        "evaluation": {"returns": [[9, -2.0]]},
        "logger": {"wandb_id": "abc"},
    }


def test_learning_begins_after_the_warm_up_once_a_batch_is_stored():
    assert not learning_begun(frames=999, stored=999, init_random_frames=1000, batch_size=256)
    assert learning_begun(frames=1000, stored=1000, init_random_frames=1000, batch_size=256)
    assert not learning_begun(frames=300, stored=100, init_random_frames=0, batch_size=256)  # a small buffer
