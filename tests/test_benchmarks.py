"""The benchmark scripts run and print their one JSON line (tiny sizes; no timing is checked)."""

import json
import subprocess
import sys

import pytest

from conftest import ROOT, train_env


@pytest.mark.slow
def test_memory_benchmark_reports_acting_and_probe_rss():
    command = [sys.executable, str(ROOT / "benchmarks" / "memory.py"), "--observations", "300"]
    command += ["--calls", "3", "--call-observations", "20", "--train-frames", "0"]
    result = subprocess.run(command, capture_output=True, text=True, env=train_env(), timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["act_observations"] == 300 and report["probe_calls"] == 3
    assert report["act_peak_rss_mb"] >= report["act_rss_before_mb"] > 0
    assert report["probe_rss_after_mb"] >= report["probe_rss_before_mb"] > 0
