"""Checkpoints, exact resume after SIGKILL, determinism, and resume's errors."""

import json
import os
import signal
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from cbdpi.checkpoint import read_state, save_checkpoint
from cbdpi.checkpoint_layout import latest_checkpoint
from cbdpi.env_state import EpisodeReplay
from cbdpi.log_files import rewind_csv_logs
from cbdpi.process import EXIT_STOPPED
from cbdpi.run import train
from conftest import compose_config, run_train, start_train, wait_until

pytestmark = pytest.mark.slow  # full runs, killed and resumed

# Pendulum episodes are 200 steps: checkpoints at 120, 240, ... fall mid-episode, so a resume must
# restore a running simulator, not just start a new episode.
SMALL = [
    "env=Pendulum-v1",
    "critics=2",
    "compile=false",
    "threads=1",
    "replay_buffer.batch_size=32",
    "collector.total_frames=600",
    "collector.init_random_frames=50",
    "schedule.critic_gradient_steps=2",
    "schedule.actor_gradient_steps=2",
    "schedule.vae_gradient_steps=2",
    "loss.num_greedy_samples=16",
    "loss.num_vae_samples=4",
    "actor.num_candidates=128",
    "network.critic_hidden=[32]",
    "network.actor_hidden=[32]",
    "network.vae_hidden=[32]",
    "eval.interval=150",
    "eval.episodes=1",
    "logger.log_interval=25",
    "checkpoint.interval=120",
]


def _run(args, cwd):
    result = run_train(args, cwd)
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def _logs(run_dir: Path) -> dict:
    """Every logged scalar except wall-clock rates, as the CSV files' text."""
    scalars = run_dir / "cbdpi_Pendulum-v1" / "scalars"
    return {str(p.relative_to(scalars)): p.read_text() for p in sorted(scalars.rglob("*.csv")) if "perf" not in p.parts}


def _final_state(run_dir: Path) -> dict:
    return read_state(Path(latest_checkpoint(str(run_dir))) / "state.pt")


def _assert_same_learning_state(a: dict, b: dict):
    assert a["frames"] == b["frames"]
    assert a["loss"].keys() == b["loss"].keys()
    for key in a["loss"]:
        assert torch.equal(a["loss"][key], b["loss"][key]), key
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])
    assert a["hooks"]["evaluation"]["returns"] == b["hooks"]["evaluation"]["returns"]


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("straight") / "run"
    _run([*SMALL, f"hydra.run.dir={run_dir}"], run_dir.parent)
    return run_dir


def test_same_seed_same_logs_and_parameters(straight_run, tmp_path):
    again = tmp_path / "again"
    _run([*SMALL, f"hydra.run.dir={again}"], tmp_path)
    logs = _logs(straight_run)
    assert "eval/return.csv" in logs and "train/loss_critic.csv" in logs
    assert logs == _logs(again)
    _assert_same_learning_state(_final_state(straight_run), _final_state(again))
    other_seed = tmp_path / "seed1"
    _run([*SMALL, "seed=1", "collector.total_frames=150", f"hydra.run.dir={other_seed}"], tmp_path)
    first_eval = _logs(other_seed)["eval/return.csv"].splitlines()[0]
    assert first_eval.startswith("150,") and first_eval != logs["eval/return.csv"].splitlines()[0]


@pytest.mark.parametrize("stop_signal", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_stop_then_resume_equals_straight_run(straight_run, tmp_path, stop_signal):
    run_dir = tmp_path / "killed"
    process = start_train([*SMALL, f"hydra.run.dir={run_dir}"], tmp_path)
    # wait for the first checkpoint, then stop it
    wait_until(process, lambda: latest_checkpoint(str(run_dir)) is not None, timeout=240)
    process.send_signal(stop_signal)
    _, stderr = process.communicate(timeout=120)
    killed_at = int(Path(latest_checkpoint(str(run_dir))).name)
    assert killed_at < 600  # it really stopped mid-run
    if stop_signal == signal.SIGKILL:
        assert not (run_dir / "summary.json").exists()
    else:  # SIGTERM: finish the step under way, checkpoint there, exit 75 ("stopped, resume me")
        assert process.returncode == EXIT_STOPPED and b"interrupted at frame" in stderr, stderr[-2000:]
        assert json.loads((run_dir / "summary.json").read_text())["frames"] == killed_at

    result = _run([f"resume={run_dir}"], tmp_path)
    assert "cannot be restored mid-episode" not in result.stderr
    assert _logs(run_dir) == _logs(straight_run)
    _assert_same_learning_state(_final_state(run_dir), _final_state(straight_run))
    summary = json.loads((run_dir / "summary.json").read_text())
    assert (
        summary["frames"] == 600
        and summary["eval_returns"] == json.loads((straight_run / "summary.json").read_text())["eval_returns"]
    )
    assert (run_dir / ".hydra" / "overrides.yaml").read_text().count("resume") == 0  # original kept


def test_finished_run_is_not_restarted_and_its_settings_cannot_change(straight_run, tmp_path):
    result = run_train([f"resume={straight_run}"], tmp_path, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == (
        f"cbdpi: error: resume={str(straight_run)!r}: this run already finished (600 of 600 frames); "
        "pass collector.total_frames=<more> to extend it"
    )
    result = run_train([f"resume={straight_run}", "critics=4"], tmp_path, timeout=120)
    assert result.returncode == 2 and "critics: cannot change when resuming" in result.stderr


def test_checkpoint_write_is_atomic(tmp_path, monkeypatch):
    run_dir = str(tmp_path)
    save_checkpoint(run_dir, {"frames": 10, "value": 1})
    first = latest_checkpoint(run_dir)

    def crash(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(OSError):
        save_checkpoint(run_dir, {"frames": 20, "value": 2})
    assert latest_checkpoint(run_dir) == first  # a failed write leaves the previous one in place
    monkeypatch.undo()
    save_checkpoint(run_dir, {"frames": 20, "value": 2})
    save_checkpoint(run_dir, {"frames": 20, "value": 3})  # same frame: a new folder, never overwritten
    assert torch.load(Path(latest_checkpoint(run_dir)) / "state.pt")["value"] == 3
    assert sorted(os.listdir(tmp_path / "checkpoints")) == ["000000020_1", "LATEST"]


def test_rewind_csv_logs_drops_rows_after_the_checkpoint(tmp_path):
    log = tmp_path / "scalars" / "eval"
    log.mkdir(parents=True)
    (log / "return.csv").write_text("30,-1.0\n60,-2.0\n90,-3.0\n12")  # last line half written
    rewind_csv_logs(str(tmp_path), 60)
    assert (log / "return.csv").read_text() == "30,-1.0\n60,-2.0\n"


def test_resume_with_a_memory_mapped_buffer(tmp_path):
    overrides = [*SMALL, "replay_buffer.memmap=true", "collector.total_frames=150", "checkpoint.interval=0"]
    cfg = compose_config(overrides)
    longer = compose_config([*overrides, "collector.total_frames=250"])
    train(cfg, str(tmp_path))
    assert (tmp_path / "replay_buffer").is_dir()  # the live buffer is on disk under the run
    state = read_state(Path(latest_checkpoint(str(tmp_path))) / "state.pt")
    summary = train(longer, str(tmp_path), resume=True)
    assert state["frames"] == 150 and summary["frames"] == 250
    assert summary["updates"] == state["updater"]["num_updates"] + 100


def test_resuming_drops_a_stop_summary_that_went_past_the_checkpoint(tmp_path):
    # a stop's summary.json says how far the stopped process got; a run resumed from an earlier
    # checkpoint is short of that until it catches up, and the logs read back must say so
    from cbdpi.analysis.runs import load_run
    from cbdpi.run import Run

    overrides = [*SMALL, "collector.total_frames=150", "checkpoint.interval=0", "eval.interval=50"]
    train(compose_config(overrides), str(tmp_path))
    stop = {"interrupted": True, "frames": 230, "eval_returns": [[50, -1.0]]}
    (tmp_path / "summary.json").write_text(json.dumps(stop))
    assert load_run(tmp_path).frames == 230  # the stop, as written
    Run(compose_config([*overrides, "collector.total_frames=250"]), str(tmp_path), resume=True)
    assert not (tmp_path / "summary.json").exists()
    assert load_run(tmp_path).frames == 150  # the checkpoint's frames: the last evaluation's step


def test_episode_replay_keeps_every_action_past_its_first_buffer():
    # 2500 steps: the 1024-action buffer grows twice; a reset empties it
    replay = EpisodeReplay()
    taken = [torch.tensor([float(i), -float(i)]) for i in range(2500)]
    for action in taken:
        replay._step(TensorDict({"action": action}, []), TensorDict({}, []))
    recorded = replay.actions
    assert len(recorded) == 2500
    torch.testing.assert_close(torch.stack(recorded), torch.stack(taken))
    recorded[0].fill_(7.0)  # copies: changing them leaves the record as it was
    assert replay.actions[0].tolist() == [0.0, -0.0]
    replay._reset_env_preprocess(TensorDict({}, []))
    assert replay.actions == []
    replay._step(TensorDict({"action": torch.tensor([3.0, 4.0])}, []), TensorDict({}, []))
    assert [a.tolist() for a in replay.actions] == [[3.0, 4.0]]


def _buffer(storage_kind: str, capacity: int, scratch: Path):
    from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer

    if storage_kind == "memmap":
        return TensorDictReplayBuffer(storage=LazyMemmapStorage(capacity, scratch_dir=str(scratch)))
    return TensorDictReplayBuffer(storage=LazyTensorStorage(capacity))


def _transitions(start: int, count: int) -> TensorDict:
    steps = torch.arange(start, start + count)
    return TensorDict(
        {
            "observation": steps[:, None].float().expand(count, 3),
            "action": -steps[:, None].float(),
            "next": {"reward": steps[:, None].double(), "done": (steps % 7 == 0)[:, None]},
        },
        [count],
    )


@pytest.mark.parametrize("storage_kind", ["memory", "memmap"])
@pytest.mark.parametrize("written", [13, 29], ids=["partly-filled", "wrapped-around"])
def test_checkpoint_holds_the_filled_rows_and_restores_the_buffer_exactly(tmp_path, storage_kind, written):
    from cbdpi.checkpoint import BUFFER_ROWS_DIR, load_checkpoint

    capacity = 16 if written > 16 else 1000
    buffer = _buffer(storage_kind, capacity, tmp_path / "live")
    buffer.extend(_transitions(0, written))
    folder = Path(save_checkpoint(str(tmp_path / "run"), {"frames": written}, buffer))
    rows = min(written, capacity)
    # sized by content: the rows written, not the capacity
    assert (folder / BUFFER_ROWS_DIR / "observation.memmap").stat().st_size == rows * 3 * 4

    restored = _buffer(storage_kind, capacity, tmp_path / "live2")
    state = load_checkpoint(str(tmp_path / "run"), restored)
    assert state == {"frames": written}
    assert len(restored) == len(buffer) == rows
    writer = {"_cursor": written % capacity, "_write_count": written}
    assert restored.writer.state_dict() == buffer.writer.state_dict() == writer
    assert (restored.storage._storage[:rows] == buffer.storage._storage[:rows]).all()
    for copy in (buffer, restored):  # the next writes land on the same rows, sampling draws the same
        copy.extend(_transitions(written, 5))
    torch.manual_seed(5)
    first = buffer.sample(8)
    torch.manual_seed(5)
    second = restored.sample(8)
    assert (first == second).all() and len(restored) == len(buffer)
    assert (restored.storage._storage[: len(buffer)] == buffer.storage._storage[: len(buffer)]).all()


def test_resume_with_a_wrapped_around_buffer_equals_straight_run(tmp_path):
    # capacity 40 < 150 frames: the buffer has wrapped around when the checkpoint is written
    overrides = [*SMALL, "replay_buffer.capacity=40", "checkpoint.interval=0", "eval.interval=0"]
    longer = compose_config([*overrides, "collector.total_frames=250"])
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    train(longer, str(straight))
    train(compose_config([*overrides, "collector.total_frames=150"]), str(resumed))
    halfway = _final_state(resumed)
    assert halfway["replay_buffer"]["rows"] == 40 and halfway["replay_buffer"]["_writer"]["_cursor"] == 150 % 40
    train(longer, str(resumed), resume=True)
    end, straight_end = _final_state(resumed), _final_state(straight)
    _assert_same_learning_state(end, straight_end)
    writer = {"_cursor": 250 % 40, "_write_count": 250}
    assert end["replay_buffer"]["_writer"] == straight_end["replay_buffer"]["_writer"] == writer
    rows = [TensorDict.load_memmap(Path(latest_checkpoint(str(run))) / "replay_rows") for run in (resumed, straight)]
    assert rows[0].batch_size == (40,) and (rows[0] == rows[1]).all()


@pytest.mark.parametrize("new_world", [True, False], ids=["new-world-per-episode", "one-world-control"])
def test_box2d_resume_mid_episode_equals_straight_run(tmp_path, new_world):
    # A Box2D world outlives an episode, and before the episode under way at the stop the straight
    # run's env did other things in its world (resets, earlier episodes) than the resumed run's new
    # env does before replaying it. With a new world per episode the replay is exact; with the one
    # world Gymnasium keeps, the resumed run drifts from the straight one (the control).
    overrides = ["env=BipedalWalker-v3", *SMALL[1:], "checkpoint.interval=0", "eval.interval=0"]
    overrides += ["collector.init_random_frames=150", f"env.new_world_per_episode={str(new_world).lower()}"]
    longer = compose_config([*overrides, "collector.total_frames=300"])
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    train(longer, str(straight))
    train(compose_config([*overrides, "collector.total_frames=200"]), str(resumed))
    assert len(_final_state(resumed)["env"]["actions"]) > 0  # stopped mid-episode
    train(longer, str(resumed), resume=True)
    rows = [TensorDict.load_memmap(Path(latest_checkpoint(str(run))) / "replay_rows") for run in (resumed, straight)]
    assert rows[0].batch_size == (300,) and (rows[0][:200] == rows[1][:200]).all()
    assert bool((rows[0] == rows[1]).all()) == new_world
    if new_world:
        _assert_same_learning_state(_final_state(resumed), _final_state(straight))
