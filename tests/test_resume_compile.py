"""A run resumes with ``compile`` changed: both fits save torch.optim.Adam's state format."""

import pytest

from cbdpi.run import train
from conftest import TINY, compose_config


@pytest.mark.slow
@pytest.mark.parametrize(
    "first, then", [("true", "false"), ("false", "true")], ids=["compiled-then-eager", "eager-then-compiled"]
)
def test_resume_with_compile_changed(tmp_path, first, then):
    base = ["env=Pendulum-v1", *TINY, "eval.interval=0", "logger.backend=none", "checkpoint.interval=0"]
    train(compose_config([*base, f"compile={first}"]), str(tmp_path))
    summary = train(compose_config([*base, f"compile={then}", "collector.total_frames=90"]), str(tmp_path), resume=True)
    assert summary["frames"] == 90 and summary["updates"] == 71  # updates from frame 20 on
