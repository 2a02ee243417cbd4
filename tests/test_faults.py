"""Faults a run survives with nothing it saved lost: a checkpoint that is corrupt or would run code
when loaded, a disk that refuses a write, logs of a stopped run, the last good state after a
diverging update, collector processes acting with the learner's weights. docs/running.md's fault
table names these tests."""

import builtins
import errno
import json
import os
import re
import resource
import shutil
import signal
import struct
import subprocess
from pathlib import Path

import pytest
import torch

from cbdpi.checkpoint import DIGEST_FILE, STATE_FILE, load_checkpoint, save_checkpoint
from cbdpi.checkpoint_layout import CHECKPOINT_DIR, LATEST, latest_checkpoint
from cbdpi.errors import CheckpointWriteError, ConfigError, NonFiniteLossError
from cbdpi.process import EXIT_WRITE_FAILED
from cbdpi.run import Run, train
from conftest import ROOT, TINY, compose_config, train_command, train_env

PENDULUM = ["env=Pendulum-v1", *TINY, "eval.interval=0", "logger.backend=none"]


def _flip_a_byte(path: Path) -> None:
    """Corruption that keeps the file's size: a bit flip, a bad sector copied over."""
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _snapshot(run_dir: Path) -> dict:
    """Every file of a directory with its content (a run's lock and Hydra's log aside)."""
    skip = {"run.lock", "train.log"}
    return {
        str(p.relative_to(run_dir)): p.read_bytes()
        for p in sorted(run_dir.rglob("*"))
        if p.is_file() and p.name not in skip
    }


# ---------------------------------------------------------------- generations and digests


def test_checkpoints_keep_generations_and_fall_back_past_a_corrupt_one(tmp_path, capsys):
    run_dir = str(tmp_path)
    for frames in (10, 20, 30):
        save_checkpoint(run_dir, {"frames": frames, "weights": torch.full((100,), float(frames))}, keep=2)
    root = tmp_path / CHECKPOINT_DIR
    assert sorted(os.listdir(root)) == ["000000020", "000000030", LATEST]
    assert (root / "000000030" / DIGEST_FILE).read_text().endswith(f"  {STATE_FILE}\n")
    assert load_checkpoint(run_dir)["frames"] == 30 and capsys.readouterr().err == ""

    _flip_a_byte(root / "000000030" / STATE_FILE)  # still a valid zip with that byte in a tensor's data
    before = _snapshot(tmp_path)
    state = load_checkpoint(run_dir)
    assert state["frames"] == 20 and torch.equal(state["weights"], torch.full((100,), 20.0))
    warning = capsys.readouterr().err.strip().splitlines()
    assert warning == [
        f"cbdpi: warning: the checkpoint {root / '000000030'} is unusable ({root / '000000030' / STATE_FILE} fails "
        f"its sha256 digest); using the one before it, {root / '000000020'} (frame 20): frames 21-30 are not in it"
    ]
    assert _snapshot(tmp_path) == before  # reading changes nothing

    (root / "000000020" / STATE_FILE).write_bytes(b"")  # truncated: none is usable
    with pytest.raises(ConfigError) as err:
        load_checkpoint(run_dir)
    message = str(err.value)
    assert message.startswith(f"resume={run_dir!r}: the checkpoint {root / '000000030'} is unreadable (")
    assert "so is every one before it" in message and "\n" not in message

    # a run that went on from an older checkpoint writes on from there: the newer ones are of a future abandoned
    save_checkpoint(run_dir, {"frames": 25}, keep=2)
    assert sorted(os.listdir(root)) == ["000000020", "000000025", LATEST]


@pytest.mark.slow
def test_a_run_resumed_past_a_corrupt_checkpoint_trains_from_the_one_before(tmp_path, capfd):
    run_dir = tmp_path / "run"
    overrides = [*PENDULUM, "collector.total_frames=60"]
    train(compose_config(overrides), str(run_dir))  # checkpoints at 40 and 60
    root = run_dir / CHECKPOINT_DIR
    _flip_a_byte(root / "000000060" / "replay_rows" / "observation.memmap")
    capfd.readouterr()
    summary = train(compose_config([*PENDULUM, "collector.total_frames=80"]), str(run_dir), resume=True)
    warnings = [line for line in capfd.readouterr().err.splitlines() if line.startswith("cbdpi: warning:")]
    assert warnings == [
        f"cbdpi: warning: the checkpoint {root / '000000060'} is unusable "
        f"({root / '000000060' / 'replay_rows' / 'observation.memmap'} fails its sha256 digest); using the one "
        f"before it, {root / '000000040'} (frame 40): frames 41-60 will be trained again"
    ]
    assert summary["frames"] == 80 and summary["updates"] == 80 - 20 + 1
    assert sorted(os.listdir(root)) == ["000000040", "000000080", LATEST]  # the unusable one went


@pytest.mark.slow
def test_a_corrupt_replay_row_file_is_one_line_and_changes_nothing(tmp_path):
    run_dir = tmp_path / "run"
    train(compose_config([*PENDULUM, "collector.total_frames=40", "checkpoint.keep=1"]), str(run_dir))
    _flip_a_byte(Path(latest_checkpoint(str(run_dir))) / "replay_rows" / "observation.memmap")
    before = _snapshot(run_dir)
    with pytest.raises(ConfigError) as err:
        train(compose_config([*PENDULUM, "collector.total_frames=60", "checkpoint.keep=1"]), str(run_dir), resume=True)
    assert "observation.memmap fails its sha256 digest" in str(err.value) and "\n" not in str(err.value)
    assert _snapshot(run_dir) == before


@pytest.mark.slow
@pytest.mark.parametrize("other", ["algo=sac", "env=MountainCarContinuous-v0"])
def test_a_checkpoint_of_another_algorithm_or_env_is_one_line_and_changes_nothing(tmp_path, other):
    run_dir, foreign = tmp_path / "run", tmp_path / "foreign"
    train(compose_config([*PENDULUM, "collector.total_frames=40"]), str(run_dir))
    other_overrides = [*PENDULUM, other] if other.startswith("algo") else [other, *PENDULUM[1:]]
    train(compose_config([*other_overrides, "collector.total_frames=40"]), str(foreign))
    shutil.rmtree(run_dir / CHECKPOINT_DIR)
    shutil.copytree(foreign / CHECKPOINT_DIR, run_dir / CHECKPOINT_DIR)  # the wrong run's files copied in
    before = _snapshot(run_dir)
    with pytest.raises(ConfigError) as err:
        train(compose_config([*PENDULUM, "collector.total_frames=60"]), str(run_dir), resume=True)
    assert "is of another configuration than the run's config.yaml" in str(err.value) and "\n" not in str(err.value)
    assert _snapshot(run_dir) == before


# ---------------------------------------------------------------- loading cannot run code


class _CallsOpen:
    """Unpickled, calls ``open(path, "w")``: the file appearing means the pickle ran code."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return builtins.open, (self.path, "w")


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path, capsys):
    marker = tmp_path / "the payload ran"
    run_dir = str(tmp_path / "run")
    save_checkpoint(run_dir, {"frames": 10, "payload": _CallsOpen(marker)})  # digests match: a crafted file
    with pytest.raises(ConfigError) as err:
        load_checkpoint(run_dir)
    assert str(err.value) == (
        f"resume={run_dir!r}: {Path(latest_checkpoint(run_dir)) / STATE_FILE} would call io.open when loaded; "
        "refused (a cbdpi checkpoint holds tensors, numbers and RNG states only)"
    )
    assert not marker.exists() and capsys.readouterr().err == ""


def test_no_code_that_loads_run_files_unpickles_code():
    sources = [*ROOT.glob("cbdpi/**/*.py"), *ROOT.glob("benchmarks/*.py"), *ROOT.glob("tests/*.py"), ROOT / "train.py"]
    unsafe = "weights_only=" + "False"  # spelled apart: this file names it without using it
    offenders = [str(p.relative_to(ROOT)) for p in sources if unsafe in p.read_text()]
    assert offenders == []


# ---------------------------------------------------------------- write failures


@pytest.mark.slow
def test_a_refused_checkpoint_write_keeps_the_previous_generation(tmp_path, monkeypatch):
    # ENOSPC where a full disk reports it on a delayed-allocation file system: at fsync
    run_dir = tmp_path / "run"
    overrides = [*PENDULUM, "checkpoint.interval=20", "collector.total_frames=60"]
    real_fsync = os.fsync

    def full_disk_after_the_first_checkpoint(fd):
        if latest_checkpoint(str(run_dir)) is not None:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", full_disk_after_the_first_checkpoint)
    with pytest.raises(CheckpointWriteError) as err:
        train(compose_config(overrides), str(run_dir))
    monkeypatch.undo()
    root = run_dir / CHECKPOINT_DIR
    assert str(err.value) == (
        f"could not write the checkpoint at frame 40 in {root} (ENOSPC: No space left on device); the previous one, "
        f"{root / '000000020'}, is kept; make room (or raise the file-size limit), then continue with: "
        f"python train.py resume={run_dir}"
    )
    assert sorted(os.listdir(root)) == ["000000020", LATEST]  # no half-written folder left
    assert load_checkpoint(str(run_dir))["frames"] == 20
    assert train(compose_config(overrides), str(run_dir), resume=True)["frames"] == 60


def test_a_checkpoint_that_cannot_fit_the_disk_is_not_begun(tmp_path, monkeypatch):
    save_checkpoint(str(tmp_path), {"frames": 10})
    monkeypatch.setattr(shutil, "disk_usage", lambda path: shutil._ntuple_diskusage(10**9, 10**9 - 100, 100))
    with pytest.raises(CheckpointWriteError, match=r"\(ENOSPC: No space left on device: it needs 0\.0 MiB, 0\.0 MiB"):
        save_checkpoint(str(tmp_path), {"frames": 20, "weights": torch.zeros(1000)})
    assert sorted(os.listdir(tmp_path / CHECKPOINT_DIR)) == ["000000010", LATEST]


def _file_size_limit(limit: int):
    def apply():
        # SIGXFSZ would kill the process at the limit; ignored, the write fails with EFBIG instead
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


@pytest.mark.slow
def test_a_file_size_limit_stops_train_py_with_one_line_and_its_exit_status(tmp_path):
    run_dir = tmp_path / "run"
    overrides = ["env=Pendulum-v1", *TINY, "collector.total_frames=40"]
    train(compose_config(overrides), str(run_dir))
    before = sorted(os.listdir(run_dir / CHECKPOINT_DIR))
    # state.pt is ~70 kB; the logs and Hydra's files stay well under 32 kB
    limited = subprocess.run(
        train_command(f"resume={run_dir}", "collector.total_frames=60"),
        cwd=tmp_path,
        env=train_env(),
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=_file_size_limit(32 * 1024),
    )
    assert limited.returncode == EXIT_WRITE_FAILED, limited.stderr[-3000:]
    assert "Traceback" not in limited.stderr
    root = run_dir / CHECKPOINT_DIR
    assert limited.stderr.strip().splitlines()[-1] == (
        f"cbdpi: error: could not write the checkpoint at frame 60 in {root} (EFBIG: File too large); "
        f"the previous one, {latest_checkpoint(str(run_dir))}, is kept; make room (or raise the file-size limit), "
        f"then continue with: python train.py resume={run_dir}"
    )
    assert sorted(os.listdir(root)) == before
    longer = compose_config([*overrides, "collector.total_frames=60"])
    assert train(longer, str(run_dir), resume=True)["frames"] == 60


# ---------------------------------------------------------------- each step logged once


def _stopped_after_its_checkpoint(run_dir: Path, overrides: list[str]) -> None:
    """A run whose logs reach frame 60 and whose checkpoint is at 40, as one killed after it
    logged frames 41-60 and before it saved them; then resumed to 60."""
    train(compose_config([*overrides, "collector.total_frames=40"]), str(run_dir))
    at_40 = run_dir.parent / "checkpoints at 40"
    shutil.copytree(run_dir / CHECKPOINT_DIR, at_40)
    longer = compose_config([*overrides, "collector.total_frames=60"])
    train(longer, str(run_dir), resume=True)
    shutil.rmtree(run_dir / CHECKPOINT_DIR)
    shutil.copytree(at_40, run_dir / CHECKPOINT_DIR)
    train(longer, str(run_dir), resume=True)


LOGGED = ["env=Pendulum-v1", *TINY, "checkpoint.interval=0", "eval.interval=20"]


@pytest.mark.slow
def test_a_resumed_tensorboard_run_shows_each_step_once(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = tmp_path / "run"
    _stopped_after_its_checkpoint(run_dir, [*LOGGED, "logger.backend=tensorboard"])
    events = EventAccumulator(str(run_dir / "cbdpi_Pendulum-v1"))
    events.Reload()
    assert len(list((run_dir / "cbdpi_Pendulum-v1").glob("events.out.tfevents.*"))) == 3
    steps = [event.step for event in events.Scalars("eval/return")]
    assert steps == [20, 40, 60]
    for tag in events.Tags()["scalars"]:
        tag_steps = [event.step for event in events.Scalars(tag)]
        assert len(tag_steps) == len(set(tag_steps)), (tag, tag_steps)


def _wandb_records(path: Path):
    """The records of a wandb run file (wandb's LevelDB-style log of protobuf records)."""
    from wandb.proto import wandb_internal_pb2

    data, block, pos, pending = path.read_bytes(), 32768, 7, b""
    assert data[:4] == b":W&B"
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a header is padding
            pos += block - pos % block
            continue
        _, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        pending += data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):  # a full record, or the last piece of one
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            pending = b""
            yield record


@pytest.mark.slow
def test_a_resumed_wandb_run_logs_each_step_once(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_SILENT", "true")
    run_dir = tmp_path / "run"
    _stopped_after_its_checkpoint(run_dir, [*LOGGED, "logger.backend=wandb"])
    files = sorted((run_dir / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(files) == 3 and len({path.name for path in files}) == 1  # one wandb run, three processes
    # what wandb keeps of them when synced: each process's rows after the rewind to its branch point
    # (resume_from) of the history before it
    history, branches = [], []
    for path in files:
        rows = []
        for record in _wandb_records(path):
            if record.WhichOneof("record_type") == "run" and record.run.HasField("branch_point"):
                branches.append(record.run.branch_point.value)
                history = [row for row in history if row["_step"] <= record.run.branch_point.value]
            if record.WhichOneof("record_type") == "history":
                rows.append(
                    {item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in record.history.item}
                )
        history += rows
    assert branches == [40, 40]
    evaluated = [row["_step"] for row in history if "eval/return" in row]
    steps = [row["_step"] for row in history]
    assert evaluated == [20, 40, 60] and steps == sorted(set(steps))


# ---------------------------------------------------------------- the remaining paths


@pytest.mark.slow
def test_a_run_resumed_from_the_last_good_state_after_a_diverging_update_trains_on(tmp_path, monkeypatch):
    from cbdpi.algo.updater import CBDPIUpdater

    update = CBDPIUpdater.update

    def diverges_at_update_10(self, batch, noise=None):
        metrics = update(self, batch, noise)
        if self.num_updates == 10:  # as a learning-rate spike would leave it
            with torch.no_grad():
                next(self.loss.parameters()).fill_(float("nan"))
        return metrics

    monkeypatch.setattr(CBDPIUpdater, "update", diverges_at_update_10)
    overrides = [*PENDULUM, "checkpoint.interval=0"]
    with pytest.raises(NonFiniteLossError, match="during update 10: .*; the last good state is saved in"):
        train(compose_config(overrides), str(tmp_path))
    monkeypatch.undo()
    saved = load_checkpoint(str(tmp_path))
    assert saved["updater"]["num_updates"] == 9 and saved["frames"] == 29  # updates from frame 20, one a frame
    summary = train(compose_config(overrides), str(tmp_path), resume=True)
    assert summary["frames"] == 60 and summary["updates"] == 9 + (60 - 29)
    end = load_checkpoint(str(tmp_path))
    assert all(torch.isfinite(value).all() for value in end["loss"].values() if value.is_floating_point())
    assert not torch.equal(end["loss"]["actor_network.net.w_input"], saved["loss"]["actor_network.net.w_input"])


def _accept_positive_actions_only(actor_network) -> None:
    """pi(s, a) = sigmoid(1000 relu(a) - 10): a candidate is accepted (almost surely) exactly when
    its action is positive; an untrained network accepts any with probability 1/2."""
    net = actor_network.net
    with torch.no_grad():
        for param in net.parameters():
            param.zero_()
        net.w_input[0, 0, 0] = 1.0
        weight, bias = net.output_layer
        weight.view(-1)[0] = 1000.0
        bias.fill_(-10.0)


@pytest.mark.slow
def test_collector_processes_act_with_the_learners_current_weights(tmp_path):
    # On the CPU TorchRL's workers read the learner's parameters from shared memory, so this holds
    # with or without the sync Run.step makes after every update (a copy on another device needs it).
    cfg = compose_config(
        [*PENDULUM, "collector.num_collectors=2", "collector.frames_per_batch=2", "collector.init_random_frames=0"]
    )
    run = Run(cfg, str(tmp_path))
    try:
        batches = iter(run.collector)
        before = torch.cat([next(batches)["action"].reshape(-1) for _ in range(10)])
        _accept_positive_actions_only(run.actor.network)
        run.collector.update_policy_weights_()  # what Run.step does after a batch's updates
        next(batches)  # a batch the workers may have begun before the sync
        after = torch.cat([next(batches)["action"].reshape(-1) for _ in range(10)])
    finally:
        run.collector.shutdown()
        run.close()
    assert (before < 0).any() and (before > 0).any()  # untrained: uniform over [-2, 2]
    assert (after > 0).all()


def test_the_fault_table_names_tests_that_exist():
    table = (ROOT / "docs" / "running.md").read_text().split("## Faults", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| ") and not line.startswith("| fault")]
    named = [
        name for row in rows for name in re.findall(r"`((?:test_\w+\.py::)?test_\w+|test_\w+\.py)`", row.split("|")[-2])
    ]
    assert len(rows) >= 15 and len(named) >= len(rows)
    for name in named:
        file, _, test = name.rpartition("::") if "::" in name else ("test_faults.py", "", name)
        source = (ROOT / "tests" / (name if name.endswith(".py") else file)).read_text()
        assert name.endswith(".py") or f"def {test}(" in source, name
