"""CBDPI on a GPU: the update equals the CPU's on the same batch and draws, a run resumes exactly,
same-seed runs are identical under deterministic algorithms, and the replay buffer can live on
the device. ``gpu``-marked: skipped where CUDA is absent; ``benchmarks/gpu_check.py`` runs them
(with the timings) on a GPU machine. ``buffer_device`` is checked everywhere."""

import copy
import json
import os

import pytest
import torch

from cbdpi.algo.loss import draw_noise
from cbdpi.algo.reference import random_batch
from cbdpi.builders import buffer_device, make_replay_buffer
from conftest import TINY, compose_config, make_loss

needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU (benchmarks/gpu_check.py)")


def test_the_buffer_lives_on_the_host_unless_asked_for_the_runs_device():
    assert buffer_device(compose_config(["env=Pendulum-v1"]), "meta") == torch.device("cpu")
    assert buffer_device(compose_config(["env=Pendulum-v1", "replay_buffer.device=auto"]), "meta").type == "meta"
    cfg = compose_config(["env=Pendulum-v1", "replay_buffer.device=auto"])
    assert make_replay_buffer(cfg, None, None, "cpu").storage.device == torch.device("cpu")


def _batch(nc, n, obs, act, device):
    torch.manual_seed(1)
    return random_batch(nc, n, obs, act, device=device)


@pytest.mark.gpu
@needs_cuda
@pytest.mark.parametrize("compile", [False, True], ids=["eager", "compiled"])
def test_update_on_cuda_equals_the_cpu_update_on_the_same_batch_and_draws(compile):
    """fp32 with TF32 off: the devices differ only in the order of their sums. After one update
    at lr 1e-4 every parameter agrees to 1e-5 relative, 1e-6 absolute: Adam's first step moves
    each weight by about lr, so a wrong target or gradient shows as an error of the order of 1e-4."""
    from cbdpi.algo.updater import CBDPIUpdater

    torch.backends.cuda.matmul.allow_tf32 = False
    torch.backends.cudnn.allow_tf32 = False
    cpu_loss = make_loss(num_critics=3, obs_dim=5, action_dim=2, hidden=(32,), compile=compile)
    cuda_loss = copy.deepcopy(cpu_loss).to("cuda")
    noise = draw_noise(cpu_loss, 3, 16)
    cpu_updater = CBDPIUpdater(cpu_loss, batch_size=16, compile=compile)
    cuda_updater = CBDPIUpdater(cuda_loss, batch_size=16, compile=compile)
    cpu_updater.update(_batch(3, 16, 5, 2, "cpu"), noise=noise)
    cuda_updater.update(_batch(3, 16, 5, 2, "cuda"), noise={k: v.to("cuda") for k, v in noise.items()})
    for (name, a), (_, b) in zip(cpu_loss.named_parameters(), cuda_loss.named_parameters(), strict=True):
        torch.testing.assert_close(b.detach().cpu(), a.detach(), rtol=1e-5, atol=1e-6, msg=name)


def _run(tmp_path, name, extra=()):
    from cbdpi.run import train

    run_dir = tmp_path / name
    cfg = compose_config(["env=Pendulum-v1", *TINY, "device=cuda", "replay_buffer.device=auto", *extra])
    return run_dir, train(cfg, str(run_dir))


@pytest.mark.gpu
@needs_cuda
def test_a_cuda_run_resumes_exactly(tmp_path):
    from cbdpi.resume import resume_config
    from cbdpi.run import train

    _, straight = _run(tmp_path, "straight")
    stopped, _ = _run(tmp_path, "stopped", ["collector.total_frames=40"])
    cfg = compose_config(["env=Pendulum-v1", *TINY, "device=cuda", "replay_buffer.device=auto"])
    cfg.resume = str(stopped)
    resumed = train(resume_config(cfg, str(stopped), []), str(stopped), resume=True)
    assert resumed["eval_returns"][-1] == straight["eval_returns"][-1]


@pytest.mark.gpu
@needs_cuda
def test_same_seed_cuda_runs_are_identical_with_deterministic_algorithms(tmp_path):
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # what cuBLAS needs to be deterministic
    torch.use_deterministic_algorithms(True)
    try:
        first, a = _run(tmp_path, "a")
        second, b = _run(tmp_path, "b")
    finally:
        torch.use_deterministic_algorithms(False)
    assert a["eval_returns"] == b["eval_returns"]
    logs = [sorted((p.name, p.read_text()) for p in d.rglob("loss_*.csv")) for d in (first, second)]
    assert logs[0] == logs[1] and logs[0]
    assert json.loads((first / "summary.json").read_text())["frames"] == 60


def test_gpu_check_dry_run_lists_its_checks_without_cuda(capsys):
    from conftest import load_benchmark

    gpu_check = load_benchmark("gpu_check")
    assert gpu_check.main(["--dry-run"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["check"] for line in lines] == ["gpu_tests", "update_ms", "train"]
    assert sum(line["time_limit_s"] for line in lines) <= 8 * 60  # one call of a 15-minute loan, with a rerun
    with pytest.raises(SystemExit):
        gpu_check.main(["--only", "nosuch"])
