"""benchmarks/export_runs.py: the small results of long runs, to keep in the repository."""

import subprocess
import sys

from cbdpi.checkpoint import save_checkpoint
from cbdpi.run_lock import run_lock
from conftest import ROOT


def _script(*args):
    script = ROOT / "benchmarks" / "export_runs.py"
    return subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, timeout=120)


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
    result = _script(str(tmp_path / "runs"), str(tmp_path / "small"))
    assert result.returncode == 0, result.stderr
    copied = sorted(str(p.relative_to(tmp_path / "small")) for p in (tmp_path / "small").rglob("*") if p.is_file())
    assert copied == sorted(f"Pendulum-v1/cbdpi/0/{name}" for name in kept)
    assert (tmp_path / "small" / "Pendulum-v1" / "cbdpi" / "0" / "summary.json").read_text() == "summary.json"
