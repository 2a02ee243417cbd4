"""The process-wide CPU settings every entry point applies first (``cbdpi.machine.tune_cpu``)."""

import subprocess
import sys

PROBE = "y = torch.full((1 << 22,), 1e-30) * 1e-10; print(int((y != 0).sum()))"  # 1e-40: denormal


def run_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


def test_denormals_are_flushed_on_every_thread_when_set_first():
    result = run_python(
        f"import torch; torch.set_num_threads(2); from cbdpi.machine import tune_cpu; tune_cpu(); {PROBE}"
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["0"] and "warning" not in result.stderr


def test_a_late_call_says_that_worker_threads_keep_denormals():
    late = f"import torch; torch.set_num_threads(2); {PROBE}; from cbdpi.machine import tune_cpu; tune_cpu(); {PROBE}"
    result = run_python(late)
    assert result.returncode == 0, result.stderr
    before, after = map(int, result.stdout.split())
    assert before == 1 << 22 and 0 < after < before  # only the calling thread flushes
    assert (
        result.stderr.strip().splitlines()[-1].startswith("cbdpi: warning: denormals are flushed on this thread only")
    )
