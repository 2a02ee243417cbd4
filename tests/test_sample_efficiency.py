"""benchmarks/sample_efficiency.py: one train.py run per (cell, seed), continued where it stopped."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cbdpi.builders import usable_cores
from cbdpi.checkpoint import save_checkpoint
from cbdpi.run_dir import checkpoint_frames, run_lock
from conftest import ROOT, TINY, load_benchmark, train_env

sample_efficiency = load_benchmark("sample_efficiency")
SCRIPT = ROOT / "benchmarks" / "sample_efficiency.py"


def _script(*args, timeout=120) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=train_env())


@pytest.mark.slow  # runs the script in subprocesses
def test_dry_run_prints_one_command_per_cell_and_seed(tmp_path):
    result = _script("--dry-run", "--grid", "pendulum", "--out", str(tmp_path / "runs"), "eval.episodes=3")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 6
    for line, (algo, seed) in zip(lines, [(algo, seed) for algo in ("cbdpi", "sac") for seed in (0, 1, 2)]):
        run_dir = tmp_path / "runs" / "Pendulum-v1" / algo / str(seed)
        expected = f"train.py env=Pendulum-v1 algo={algo} seed={seed} hydra.run.dir={run_dir} eval.episodes=3"
        expected += " collector.total_frames=15000"  # the env file's, explicit
        assert line.endswith(expected), line
    result = _script(
        "--dry-run", "--grid", "pendulum", "--cells", "sac", "--seeds", "1", "--out", str(tmp_path / "runs")
    )
    assert result.returncode == 0 and [line.split(" seed=")[1][0] for line in result.stdout.splitlines()] == ["1"]
    assert " algo=sac " in result.stdout
    result = _script("--dry-run", "--grid", "pendulum", "--cells", "sac,td3", "--out", str(tmp_path / "runs"))
    assert result.returncode == 2 and result.stderr.strip().splitlines() == [
        "sample_efficiency: error: --cells 'td3': not a cell of --grid; its cells: cbdpi, sac"
    ]
    assert not (tmp_path / "runs").exists()


@pytest.mark.slow  # runs the script in subprocesses
def test_a_bad_override_is_one_line_before_anything_starts(tmp_path):
    result = _script("--grid", "pendulum", "--out", str(tmp_path / "runs"), "critics=abc")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    line = result.stderr.strip().splitlines()[-1]
    assert line == "sample_efficiency: error: Pendulum-v1 cbdpi: critics='abc': must be an integer", line
    result = _script("--grid", "pendulum", "--out", str(tmp_path / "runs"), "critics=0")  # a range, as train.py checks
    assert result.returncode == 2 and result.stderr.strip().splitlines()[-1] == (
        "sample_efficiency: error: Pendulum-v1 cbdpi: critics=0: needs at least 1 critic"
    )
    result = _script("--grid", "pendulum", "--out", str(tmp_path / "runs"), "compile=no")  # true/false only
    assert result.returncode == 2 and result.stderr.strip().splitlines()[-1] == (
        "sample_efficiency: error: Pendulum-v1 cbdpi: compile='no': must be true or false"
    )
    result = _script("--grid", "pendulum", "--out", str(tmp_path / "runs"), "hydra/launcher=nowhere")
    assert result.returncode == 2 and "Traceback" not in result.stderr  # not a value: Hydra's own first line
    assert result.stderr.strip().splitlines()[-1].startswith("sample_efficiency: error: Pendulum-v1 cbdpi: ")
    assert not (tmp_path / "runs").exists()


def test_jobs_share_the_cores_and_a_schedule_stays_out_of_the_run_directory_name(tmp_path):
    threads = max(1, usable_cores() // 3)
    result = _script("--dry-run", "--grid", "ablations,bipedal", "--jobs", "3", "--seeds", "0", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 5
    for line, switch in zip(lines, ("network.dueling=false", "loss.stabilize=false", "actor.kind=vae")):
        assert f" {switch} " in line and " seed=0 " in line and line.endswith(f" threads={threads}")
    run_dir = tmp_path / "BipedalWalker-v3" / "cbdpi_critics_16" / "0"
    schedule = "eval.interval=5000 checkpoint.interval=2500 collector.total_frames=50000"
    assert f" hydra.run.dir={run_dir} critics=16 {schedule} threads={threads}" in lines[3]


def _started(process: subprocess.Popen) -> subprocess.Popen:
    """``process`` once /proc shows its command line: Popen returns when the exec has begun, and
    the kernel fills /proc/<pid>/cmdline in a moment later (seen empty on a loaded machine)."""
    cmdline = Path(f"/proc/{process.pid}/cmdline")
    deadline = time.monotonic() + 30
    while b"time.sleep" not in cmdline.read_bytes() and time.monotonic() < deadline:
        time.sleep(0.01)
    return process


def test_each_run_is_started_resumed_or_skipped_by_what_its_directory_holds(tmp_path):
    cell = sample_efficiency.Cell("Pendulum-v1", "cbdpi", ("critics=2",), ("collector.total_frames=600",))
    plan = sample_efficiency.Planner(tmp_path)
    run_dir = tmp_path / "Pendulum-v1" / "cbdpi_critics_2" / "0"
    job = plan(cell, 0)
    assert job.action == "start" and job.run_dir == run_dir and job.note == ""
    assert job.command[1:] == [
        str(ROOT / "train.py"),
        *("env=Pendulum-v1", "algo=cbdpi", "seed=0", f"hydra.run.dir={run_dir}", "critics=2"),
        "collector.total_frames=600",
    ]
    run_dir.mkdir(parents=True)
    (run_dir / "train.log").write_text("killed before its first checkpoint")
    assert plan(cell, 0).note == sample_efficiency.NO_CHECKPOINT

    save_checkpoint(str(run_dir), {"frames": 150})
    job = sample_efficiency.Planner(tmp_path, ("eval.episodes=3", "loss.rho=2"), threads=1)(cell, 0)
    # what the run is (critics=2, loss.rho=2) is the saved run's: only its schedule goes to the resume
    assert job.action == "resume" and job.note == "from 150 frames"
    assert job.command[2:] == [f"resume={run_dir}", "eval.episodes=3", "collector.total_frames=600", "threads=1"]
    assert sample_efficiency.Planner(tmp_path, until=100)(cell, 0).action == "skip"
    assert sample_efficiency.Planner(tmp_path, until=300)(cell, 0).command[-1] == "collector.total_frames=300"

    save_checkpoint(str(run_dir), {"frames": 600})
    assert plan(cell, 0).action == "skip" and plan(cell, 0).note == "done (600 frames)"
    assert sample_efficiency.Planner(tmp_path, ("collector.total_frames=900",))(cell, 0).action == "resume"
    # no frame count in the cell: the env file's (Pendulum-v1: 15k), also after a run to --until's
    untimed = sample_efficiency.Cell("Pendulum-v1", "cbdpi", ("critics=2",))
    assert sample_efficiency.Planner(tmp_path, until=600)(untimed, 0).action == "skip"
    job = plan(untimed, 0)
    assert job.action == "resume" and job.command[-1] == "collector.total_frames=15000"

    with run_lock(str(run_dir), "resume=x"):  # a train.py process is training it
        job = plan(untimed, 0)
    assert job.action == "skip" and job.note == f"in flight (process {os.getpid()}): left alone"
    older_train_py = [sys.executable, "-c", "import time; time.sleep(60)", f"resume={run_dir}"]  # takes no lock
    holder = _started(subprocess.Popen(older_train_py))
    try:
        job = plan(untimed, 0)
        assert job.action == "skip" and job.note == f"in flight (process {holder.pid}): left alone"
    finally:
        holder.kill()
        holder.wait()
    relative = [sys.executable, "-c", "import time; time.sleep(60)", "hydra.run.dir='Pendulum-v1/cbdpi_critics_2/0/'"]
    holder = _started(subprocess.Popen(relative, cwd=tmp_path))  # relative to its working directory, quoted
    try:
        assert plan(untimed, 0).note == f"in flight (process {holder.pid}): left alone"
    finally:
        holder.kill()
        holder.wait()
    assert plan(untimed, 0).action == "resume"


def test_a_directory_without_a_checkpoint_is_moved_out_of_the_grid(tmp_path):
    out = tmp_path / "runs"
    run_dir = out / "Pendulum-v1" / "cbdpi" / "0"
    run_dir.mkdir(parents=True)
    (run_dir / "train.log").write_text("killed before its first checkpoint")
    moved = sample_efficiency.set_aside(run_dir, out)
    assert not run_dir.exists() and (moved / "train.log").read_text() == "killed before its first checkpoint"
    assert moved.parent == tmp_path / "runs.set-aside" / "Pendulum-v1" / "cbdpi" and moved.name.startswith("0-")


@pytest.mark.slow
def test_a_stopped_grid_loses_nothing_and_the_same_command_finishes_it(tmp_path):
    out, png, table = tmp_path / "runs", tmp_path / "curves.png", tmp_path / "table.md"
    overrides = [*TINY, "collector.total_frames=500", "checkpoint.interval=40", "eval.interval=250", "threads=1"]
    command = [sys.executable, str(SCRIPT), "--grid", "pendulum-alpha", "--seeds", "0", "--out", str(out)]
    command += ["--png", str(png), "--table", str(table), *overrides]
    run_dir = out / "Pendulum-v1" / "cbdpi_loss.alpha_1.0" / "0"
    # in a process group of its own, as a terminal's foreground job is
    grid = subprocess.Popen(
        command, env=train_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    deadline = time.monotonic() + 240
    while checkpoint_frames(str(run_dir)) is None:
        assert grid.poll() is None and time.monotonic() < deadline, grid.communicate()[1][-3000:]
        time.sleep(0.1)
    os.killpg(grid.pid, signal.SIGINT)  # Ctrl-C reaches the whole group; the grid stops its run once
    time.sleep(0.2)
    os.killpg(grid.pid, signal.SIGINT)  # twice: still one signal for the run (a second would skip its checkpoint)
    _, err = grid.communicate(timeout=240)
    assert grid.returncode == 75, err[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["interrupted"] and 40 <= checkpoint_frames(str(run_dir)) == summary["frames"] < 500
    assert f"sample_efficiency: stopped {run_dir} with a checkpoint" in err and not png.exists()

    result = subprocess.run(command, env=train_env(), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"sample_efficiency: resume {run_dir} from {summary['frames']} frames" in result.stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["frames"] == 500 and not summary["interrupted"] and png.exists()
    result = _script(*command[2:])
    assert result.returncode == 0 and f"skip {run_dir}: done (500 frames)" in result.stderr


def test_export_copies_the_small_results_and_nothing_else(tmp_path):
    run_dir = tmp_path / "runs" / "Pendulum-v1" / "cbdpi" / "0"
    save_checkpoint(str(run_dir), {"frames": 150})
    with run_lock(str(run_dir), "resume=x"):
        pass
    kept = [
        "config.yaml",
        "summary.json",
        "train.log",
        ".hydra/overrides.yaml",
        "cbdpi_Pendulum-v1/scalars/eval/return.csv",
    ]
    for name in kept:
        (run_dir / name).parent.mkdir(parents=True, exist_ok=True)
        (run_dir / name).write_text(name)
    (run_dir / "wandb" / "offline-run").mkdir(parents=True)
    (run_dir / "wandb" / "offline-run" / "config.yaml").write_text("wandb's")
    result = _script("--out", str(tmp_path / "runs"), "--export", str(tmp_path / "small"))
    assert result.returncode == 0, result.stderr
    copied = sorted(str(p.relative_to(tmp_path / "small")) for p in (tmp_path / "small").rglob("*") if p.is_file())
    assert copied == sorted(f"Pendulum-v1/cbdpi/0/{name}" for name in kept)
    assert (tmp_path / "small" / "Pendulum-v1" / "cbdpi" / "0" / "summary.json").read_text() == "summary.json"
