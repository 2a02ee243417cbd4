"""train.py end to end: Hydra composition of the real configs with tiny overrides."""

import csv
import json
import math
import os
import re
import subprocess
import sys

import pytest
import yaml
from omegaconf import OmegaConf

from cbdpi.builders import check_action_spec
from cbdpi.checkpoint_layout import latest_checkpoint
from cbdpi.errors import ConfigError
from cbdpi.machine import compile_available
from cbdpi.process import EXIT_STOPPED, StopRequest
from conftest import ROOT, TINY, compose_config, run_train, train_command, train_env

pytestmark = pytest.mark.slow  # train.py end to end, in subprocesses


def test_bipedal_walker_csv_run_end_to_end(tmp_path):
    run_dir = tmp_path / "run"
    result = run_train(["env=BipedalWalker-v3", *TINY, f"hydra.run.dir={run_dir}"], tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == 60 and summary["updates"] == 41  # updates from frame 20 on
    assert len(summary["eval_returns"]) == 2
    # the machine that ran it: its CPU, and a core share of at most one per thread (up to timer noise)
    from cbdpi.hooks import cpu_model

    machine = summary["machine"]
    assert machine["cpu"] == cpu_model() and machine["logical_cpus"] == os.cpu_count()
    assert 0 < machine["core_share"] <= 1.2
    scalars = run_dir / "cbdpi_BipedalWalker-v3" / "scalars"

    def logged(name):
        with open(scalars / f"{name}.csv") as f:
            return [(int(step), float(value)) for step, value in csv.reader(f)]

    # the training metrics every logger.log_interval (10) frames from the first update (frame 20)
    for name in ("train/loss_critic", "train/loss_actor", "train/loss_vae", "perf/env_steps_per_s"):
        rows = logged(name)
        assert [step for step, _ in rows] == [20, 30, 40, 50, 60] and all(math.isfinite(v) for _, v in rows), name
    assert logged("train/updates") == [(20, 1.0), (30, 11.0), (40, 21.0), (50, 31.0), (60, 41.0)]
    assert all(v > 0 for _, v in logged("perf/env_steps_per_s"))
    # each evaluation: the return the summary holds, and its one episode's length and ending
    assert logged("eval/return") == [tuple(e) for e in summary["eval_returns"]]
    assert [step for step, _ in logged("eval/episode_length")] == [30, 60]
    assert all(1 <= length <= 1600 for _, length in logged("eval/episode_length"))  # BipedalWalker's time limit
    assert [step for step, _ in logged("eval/ended_early")] == [30, 60]
    assert {v for _, v in logged("eval/ended_early")} <= {0.0, 1.0}  # the share of its 1 episode
    assert latest_checkpoint(str(run_dir)).endswith("000000060")  # the final one
    # checkpoint.keep=2: the one before it stays to fall back on, the older ones are removed
    assert sorted(os.listdir(run_dir / "checkpoints")) == ["000000040", "000000060", "LATEST"]
    # the configuration it ran with, as a resumed run and the analysis read it back
    saved = OmegaConf.load(run_dir / "config.yaml")
    assert (saved.env.name, saved.critics, saved.replay_buffer.batch_size) == ("BipedalWalker-v3", 2, 16)
    assert (saved.collector.total_frames, saved.compile) == (60, False)
    # its name in the analysis: the algo and the overrides that change what it measures
    label = saved.label
    assert label.split()[0] == "cbdpi" and "critics=2" in label.split() and "seed=0" not in label
    # the code that ran it: this checkout's commit, +dirty where tracked files differ from it
    if (ROOT / ".git").exists():
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
        dirty = subprocess.run(["git", "-C", str(ROOT), "diff", "--quiet", "HEAD"]).returncode == 1
        assert summary["code_version"] == commit.stdout.strip() + ("+dirty" if dirty else "")
        assert f"code {summary['code_version']}" in (run_dir / "train.log").read_text()
    else:
        assert summary["code_version"] is None


def test_pendulum_wandb_offlinerun_train(tmp_path):
    run_dir = tmp_path / "run"
    env = train_env()
    env.pop("WANDB_API_KEY", None)  # offline needs no account
    result = subprocess.run(
        train_command("env=Pendulum-v1", *TINY, "logger.backend=wandb", f"hydra.run.dir={run_dir}"),
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    offline_runs = list((run_dir / "wandb").glob("offline-run-*"))
    assert len(offline_runs) == 1 and any(offline_runs[0].glob("*.wandb"))


def test_unbounded_action_space_is_a_clear_error():
    from torchrl.data import Unbounded

    with pytest.raises(ConfigError, match="not a bounded|Bounded|bounded continuous"):
        check_action_spec(Unbounded(shape=(2,)), "env.name='X'")


def test_errors_are_one_line_on_the_command_line(tmp_path):
    result = run_train(["critics=0", f"hydra.run.dir={tmp_path}"], tmp_path, timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == "cbdpi: error: critics=0: needs at least 1 critic"
    assert "Traceback" not in result.stderr
    result = run_train(["env=NoSuchGroupOption", f"hydra.run.dir={tmp_path}"], tmp_path, timeout=120)
    assert result.returncode != 0 and "Could not find 'env/NoSuchGroupOption'" in result.stderr
    assert "Traceback" not in result.stderr


def test_sigterm_stops_the_run_with_a_checkpoint_and_exit_status_75(tmp_path):
    import signal
    import time

    run_dir = tmp_path / "run"
    args = ["env=Pendulum-v1", *TINY, "collector.total_frames=100000", "eval.interval=0", f"hydra.run.dir={run_dir}"]
    proc = subprocess.Popen(
        train_command(*args),
        cwd=tmp_path,
        env=train_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    while latest_checkpoint(str(run_dir)) is None and time.time() < deadline:
        time.sleep(0.5)  # the first periodic checkpoint (frame 40) shows the loop is running
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == EXIT_STOPPED == 75, stderr[-2000:]
    assert "cbdpi: interrupted at frame" in stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["interrupted"] and 40 <= summary["frames"] < 100000
    assert latest_checkpoint(str(run_dir)).endswith(f"{summary['frames']:09d}")  # saved on SIGTERM
    last_line = (run_dir / "train.log").read_text().strip().splitlines()[-1]
    assert f"stopped by SIGTERM at frame {summary['frames']} with a checkpoint (exit status 75)" in last_line
    assert f"resume={run_dir}" in last_line


def test_sigusr2_asks_the_run_to_stop_like_sigterm():
    import signal

    before = signal.getsignal(signal.SIGUSR2)
    with StopRequest() as stop:  # SLURM's warning to a submitit job ahead of its time limit
        signal.raise_signal(signal.SIGUSR2)
        assert stop.signal == signal.SIGUSR2
    assert signal.getsignal(signal.SIGUSR2) is before  # given back after training


@pytest.fixture
def fresh_process_stop(monkeypatch):
    """cbdpi.process's record of a stop, empty for the test and put back after it."""
    import cbdpi.process

    monkeypatch.setattr(cbdpi.process, "_received", None)


def test_a_passed_on_stop_and_the_signal_it_passes_on_stop_the_run_once_in_either_order(fresh_process_stop):
    import signal

    for first, second in ((signal.SIGUSR1, signal.SIGTERM), (signal.SIGTERM, signal.SIGUSR1)):
        with StopRequest() as stop:
            signal.raise_signal(first)
            signal.raise_signal(second)  # the same stop twice: a process group's signal and its launcher's
            assert stop.signal == first
            signal.raise_signal(signal.SIGUSR1)  # passed on again: still the same stop
            with pytest.raises(KeyboardInterrupt):
                signal.raise_signal(signal.SIGINT)  # a second stop sent to the run itself: at once


def test_a_stop_a_worker_recorded_between_two_jobs_stops_its_next_run(fresh_process_stop):
    import signal

    from cbdpi.process import record_stop, stop_received

    before = {sig: signal.signal(sig, record_stop) for sig in StopRequest.SIGNALS}  # a parallel launcher's worker
    try:
        with StopRequest() as stop:
            assert stop.signal is None  # nothing recorded: the run trains
        signal.raise_signal(signal.SIGTERM)  # between jobs, or while the next run starts
        assert stop_received() == signal.SIGTERM
        with StopRequest() as stop:
            assert stop.signal == signal.SIGTERM  # it stops after one step, with a checkpoint
        assert signal.getsignal(signal.SIGTERM) is record_stop
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def test_progress_goes_to_train_log_without_a_terminal(tmp_path):
    run_dir = tmp_path / "run"
    output = tmp_path / "output.txt"
    with open(output, "w") as out:  # stdout and stderr to a file: no terminal, so no progress bar
        result = subprocess.run(
            train_command("env=Pendulum-v1", *TINY, "compile=true", f"hydra.run.dir={run_dir}"),
            cwd=tmp_path,
            env=train_env(),
            stdout=out,
            stderr=subprocess.STDOUT,
            timeout=300,
        )
    assert result.returncode == 0, output.read_text()[-3000:]
    lines = (run_dir / "train.log").read_text().splitlines()
    assert f"starting {run_dir}: env Pendulum-v1, algo cbdpi, 2 critics, device cpu, precision fp32" in lines[0]
    if compile_available():  # the compile lines, with the seconds the first update took
        assert any("first update at frame 20: compiling (torch.compile" in line for line in lines)
    done = [line for line in lines if "first update done in" in line]
    assert len(done) == 1 and float(done[0].split(" in ")[1].split(" s")[0]) > 0
    progress = [line.split(" - ", 1)[1] for line in lines if "[INFO] - frame " in line]
    assert [p.split(" ")[1] for p in progress] == ["10/60", "20/60", "30/60", "40/60", "50/60", "60/60"]
    for text in progress:  # frames, env steps/s, updates/s, last returns, ETA
        assert re.fullmatch(
            r"frame \d+/60 \(\d+%\) \| [\d.]+ env steps/s \| [\d.]+ updates/s \| train return (n/a|-?[\d.]+) "
            r"\| eval return (n/a|-?[\d.]+) \| ETA (\d+:\d\d:\d\d|n/a)",
            text,
        ), text
    # the ETA goes by the rate since updates began (frame 20): none before, one from frame 30 on
    assert [p.endswith("ETA n/a") for p in progress] == [True, True, False, False, False, False]
    assert "eval return n/a" in progress[0] and "eval return n/a" not in progress[-1]  # evaluated at 30
    assert "finished: 60 frames, 41 updates" in lines[-1]
    printed = output.read_text()
    assert "\r" not in printed and "first update done in" in printed  # no bar; the log lines on stdout


def test_compile_falls_back_to_eager_without_a_cpp_compiler(monkeypatch, capsys):
    from cbdpi.machine import resolve_compile

    cfg = compose_config(["env=Pendulum-v1", "compile=true"])
    assert resolve_compile(cfg) is True  # gcc is on this machine (CI installs none and has it)
    monkeypatch.setenv("PATH", str(tmp := ROOT / "no-such-dir"))
    monkeypatch.delenv("CXX", raising=False)
    assert not tmp.exists() and resolve_compile(cfg) is False
    assert "compile=true needs a C++ compiler" in capsys.readouterr().err


def _help_sections(text: str) -> dict[str, list[str]]:
    """``python train.py --help``'s blocks by their heading (a line ending in a colon, its text
    before any parenthesis); a blank line ends a block."""
    sections, current = {}, None
    for line in text.splitlines():
        if not line.strip():
            current = None
        elif current is None and line.endswith(":"):
            current = sections.setdefault(line.split(" (")[0].rstrip(":"), [])
        elif current is not None:
            current.append(line)
    return sections


def test_help_names_real_settings_with_their_defaults_and_every_config_groups_options(tmp_path):
    result = run_train(["--help"], tmp_path, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    sections = _help_sections(result.stdout)
    defaults = compose_config([])
    missing = object()
    named = []
    for line in sections["Main settings"]:  # "  key=value [key=value]   what it does"
        for setting in re.split(r"\s{2,}", line.strip())[0].split():
            key, shown = setting.split("=", 1)
            named.append(key)
            default = OmegaConf.select(defaults, key, default=missing)
            assert default is not missing, f"--help names {key}, which is no setting"
            if shown in ("N", "NAME", "RUN_DIR"):  # a placeholder, not a default
                continue
            options = shown.split("|")
            assert yaml.safe_load(options[0]) == default, (setting, default)  # the default, first
            if key == "algo":  # a config group: its options are conf/algo/'s files
                assert set(options) == {p.stem for p in (ROOT / "conf" / "algo").glob("*.yaml")}, line
            elif len(options) > 1:  # every alternative offered is a value the schema takes
                for option in options:
                    assert OmegaConf.select(compose_config([setting.split("=")[0] + "=" + option]), key) == option
    for key in ("critics", "seed", "collector.total_frames", "replay_buffer.batch_size", "resume", "device"):
        assert key in named, f"--help does not name {key}"
    groups = dict(line.split(": ", 1) for line in sections["Config groups"])
    assert set(groups) == {p.name for p in (ROOT / "conf").iterdir() if p.is_dir() and p.name != "hydra"}
    for group, options in groups.items():
        assert options.split(", ") == sorted(p.stem for p in (ROOT / "conf" / group).glob("*.yaml")), group


def test_help_and_bad_values_are_answered_without_loading_torch(tmp_path):
    """train.py imports torch and TorchRL only to train: --help, --cfg and a rejected value
    (checked against the schema, the ranges and the run directory) answer in about a second."""
    script = (
        "import runpy, sys\n"
        "sys.argv = ['train.py', *sys.argv[1:]]\n"
        "try:\n"
        f"    runpy.run_path({str(ROOT / 'train.py')!r}, run_name='__main__')\n"
        "finally:  # Hydra ends --help with sys.exit, train.py a rejected value\n"
        "    print('torch loaded' if 'torch' in sys.modules else 'no torch')\n"
    )
    cases = [
        (["--help"], 0, "Main settings"),
        (["--cfg", "job", "critics=3"], 0, "critics: 3"),
        (["critics=0"], 2, "cbdpi: error: critics=0: needs at least 1 critic"),
        (["compile=no"], 2, "cbdpi: error: compile='no': must be true or false"),
        ([f"resume={tmp_path}"], 2, "holds no cbdpi run"),
    ]
    for args, status, says in cases:
        result = subprocess.run(
            [sys.executable, "-c", script, *args],
            cwd=tmp_path,
            env=train_env(),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert result.returncode == status and says in result.stdout + result.stderr, (args, result.stderr[-2000:])
        assert result.stdout.strip().splitlines()[-1] == "no torch", args
