"""Bad input gets one clear line naming the setting; docs/running.md's error table is these cases."""

import os
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torchrl.envs import GymEnv, Transform, TransformedEnv

from cbdpi.checkpoint import read_state
from cbdpi.checkpoint_layout import CHECKPOINT_DIR, LATEST, latest_checkpoint
from cbdpi.command_line import check_command_line, compose_checked
from cbdpi.config import ALGOS, validate_config
from cbdpi.errors import ConfigError, NonFiniteLossError
from cbdpi.hooks import NonFiniteGuard
from cbdpi.resume import resume_config
from cbdpi.run import train
from cbdpi.run_lock import run_lock
from conftest import ROOT, compose_config, run_train
from conftest import TINY as TINY_RUN
from train import CONFIG_DIR

# Pendulum, no evaluation, no logger: the errors come from building the run, not from running it
TINY = ["env=Pendulum-v1", *TINY_RUN, "eval.interval=0", "logger.backend=none"]

# (what the user typed on top of TINY, the start of the one-line error). docs/running.md shows each.
BAD_CONFIGS = [
    (
        "env.name=CartPole-v1",
        "env.name='CartPole-v1': the action space is OneHot (discrete); Continuous BDPI needs a bounded "
        "continuous (Box) action space",
    ),
    ("env.name=NoSuchEnv-v9", "env.name='NoSuchEnv-v9': cannot create this environment"),
    ("critics=0", "critics=0: needs at least 1 critic"),
    (
        "replay_buffer.capacity=8",
        "replay_buffer.batch_size=16: is larger than replay_buffer.capacity=8: the buffer can never fill a batch",
    ),
    ("collector.total_frames=-5", "collector.total_frames=-5: must be >= 1"),
    ("algo=sac_zoo sac.lr=0", "sac.lr=0.0: must be > 0"),
    ("algo=tqc tqc.drop_per_net=25", "tqc.drop_per_net=25: must be in [0, tqc.num_quantiles=25)"),
    ("algo=td3 td3.policy_delay=0", "td3.policy_delay=0: must be >= 1"),
    ("algo=td3 td3.exploration_noise=-0.1", "td3.exploration_noise=-0.1: must be >= 0"),
    ("algo=crossq crossq.adam_betas=[0.5,1.5]", "crossq.adam_betas=[0.5, 1.5]: must be two numbers in [0, 1)"),
    ("loss.alpha=1.5", "loss.alpha=1.5: the critic learning rate of Eq. 4 must be in (0, 1]"),
    ("loss.actor_lambda=0", "loss.actor_lambda=0.0: lambda of Eq. 5 must be in (0, 1]"),
    ("loss.rho=0", "loss.rho=0.0: the advantage range of the dueling head must be > 0"),
    ("seed=-1", "seed=-1: must be in [0, 2**32)"),
    ("env.max_episode_steps=0", "env.max_episode_steps=0: must be null (the env's own limit) or >= 1"),
    (
        "replay_buffer.capacity=1000000000000",
        "replay_buffer.capacity=1000000000000: a full buffer needs 59604.6 GiB and this machine has",
    ),
    (
        "env.num_envs=2",
        "collector.frames_per_batch=1: must be a multiple of env.num_envs x collector.num_collectors = 2 "
        "(one step of every env)",
    ),
    (
        "env.observation_keys=[position]",
        "env.observation_keys=['position']: ['position'] not among the env's observations ['observation']",
    ),
    ("env.constructor=torchrl.envs.NoSuchEnv", "env.constructor='torchrl.envs.NoSuchEnv': cannot import it"),
    ("env.new_world_per_episode=sometimes", "env.new_world_per_episode='sometimes': must be auto, true or false"),
    ("checkpoint.keep=0", "checkpoint.keep=0: must be >= 1 (the newest checkpoint and the ones kept to fall back on)"),
]
if not torch.cuda.is_available():
    BAD_CONFIGS.append(("device=cuda", "device='cuda': CUDA is not available on this machine (use device=cpu or auto)"))


# Values of the wrong type, and choices that are not one (Enums): OmegaConf rejects them against
# the schema while composing, before train.py's Hydra app starts (check_command_line); "no" is not
# a bool there, only true/false are.
TYPE_ERRORS = [
    ("loss.greedy_q=max", "loss.greedy_q='max': must be one of min, q_a"),
    ("precision=fp16", "precision='fp16': must be one of fp32, bf16"),
    ("logger.backend=mlflow", "logger.backend='mlflow': must be one of csv, wandb, tensorboard, none"),
    ("loss.num_greedy_samples=1.5", "loss.num_greedy_samples=1.5: must be an integer"),
    ("replay_buffer.batch_size=big", "replay_buffer.batch_size='big': must be an integer"),
    ("compile=no", "compile='no': must be true or false"),
    ("threads=1.5", "threads=1.5: must be null or an integer"),
    ("network.critic_hidden=[a]", "network.critic_hidden=['a']: must be a list of integers"),
    ("algo=sac sac.target_entropy=high", "sac.target_entropy='high': must be \"auto\" or a number"),
    ("algo=tqc tqc.num_quantiles=many", "tqc.num_quantiles='many': must be an integer"),
    ("algo=crossq crossq.renorm_warmup=1.5", "crossq.renorm_warmup=1.5: must be an integer"),
    ("loss.nosuch=1", "loss.nosuch=1: no such setting"),
    ("algo=5", "algo=5: must be one of cbdpi, crossq, sac, sac_zoo, td3, tqc (conf/algo/)"),
    ("collector.total_frames=${nope}", "collector.total_frames='${nope}': Interpolation key 'nope' not found"),
]


@pytest.mark.slow
@pytest.mark.parametrize("override, message", BAD_CONFIGS, ids=[o for o, _ in BAD_CONFIGS])
def test_bad_config_is_a_clear_error(tmp_path, override, message):
    cfg = compose_config([*TINY, *override.split()])
    with pytest.raises(ConfigError) as err:
        train(cfg, str(tmp_path))
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


@pytest.mark.parametrize("override, message", TYPE_ERRORS, ids=[o for o, _ in TYPE_ERRORS])
def test_a_value_of_the_wrong_type_is_a_clear_error(override, message):
    with pytest.raises(ConfigError) as err:
        check_command_line([*TINY, *override.split()], CONFIG_DIR)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_compose_checked_leaves_what_is_not_a_value_to_hydra():
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        assert compose_checked(compose, "config", [*TINY, "compile=true"]).compile is True
        with pytest.raises(ConfigError, match=r"^compile='off': must be true or false$"):
            compose_checked(compose, "config", [*TINY, "compile=off"])
        with pytest.raises(HydraException, match="Ambiguous value for argument 'compile=true,false'"):
            compose_checked(compose, "config", [*TINY, "compile=true,false"])  # a sweep where none runs
        with pytest.raises(HydraException, match="Could not find 'algo/ddpg'"):
            compose_checked(compose, "config", [*TINY, "algo=ddpg"])


def test_the_schema_types_every_setting_and_the_command_line_check_accepts_good_ones():
    check_command_line(TINY, CONFIG_DIR)  # no error
    check_command_line(["-m", *TINY, "critics=1,2", "compile=true,false"], CONFIG_DIR)
    with pytest.raises(ConfigError, match=r"^critics=0: needs at least 1 critic$"):
        check_command_line(["-m", *TINY, "critics=1,0"], CONFIG_DIR)  # every job of a sweep
    for algo in ALGOS:
        cfg = compose_config([f"algo={algo}"])
        assert OmegaConf.missing_keys(cfg) == set()  # conf/ gives every setting of the schema a value
        assert OmegaConf.get_type(cfg.loss).__name__ == "LossConfig" and isinstance(cfg.compile, bool)
    assert compose_config(["loss.alpha=1"]).loss.alpha == 1.0  # an int is a fine float
    no_name = compose_config()
    no_name.env.name = "???"  # OmegaConf's MISSING: an env file that forgot it
    with pytest.raises(ConfigError, match=r"^env.name='\?\?\?': must be set$"):
        validate_config(no_name)
    plain = OmegaConf.to_container(compose_config(TINY))  # untyped: validate_config types it
    plain["critics"] = "many"
    with pytest.raises(ConfigError, match=r"^critics='many': must be an integer$"):
        validate_config(plain)


# Rejected on the command line: one line, exit code 2, and nothing created in the working
# directory (Hydra would make outputs/<env>/<date>/, or resume=<dir>/.hydra/, before the app runs).
COMMAND_LINE_ERRORS = [
    ("seed=-1", "seed=-1: must be in [0, 2**32)"),
    ("loss.num_greedy_samples=1.5", "loss.num_greedy_samples=1.5: must be an integer"),
    ("env.max_episode_steps=0", "env.max_episode_steps=0: must be null (the env's own limit) or >= 1"),
    ("compile=no", "compile='no': must be true or false"),
    ("resume=no/such/dir", "resume='no/such/dir': no such directory"),
    # found only once the env is built, after Hydra made the run directory: removed again
    (
        "env.name=CartPole-v1",
        "env.name='CartPole-v1': the action space is OneHot (discrete); Continuous BDPI needs a bounded "
        "continuous (Box) action space",
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize("override, message", COMMAND_LINE_ERRORS, ids=[o for o, _ in COMMAND_LINE_ERRORS])
def test_a_rejected_command_line_leaves_no_directory(tmp_path, override, message):
    (tmp_path / "notes.txt").write_text("the user's own file")
    before = sorted(os.walk(tmp_path))
    result = run_train(["env=Pendulum-v1", *TINY, override], tmp_path, timeout=180)
    assert result.returncode == 2, result.stderr[-3000:]
    assert result.stderr.strip().splitlines()[-1] == f"cbdpi: error: {message}"
    assert "Traceback" not in result.stderr
    assert sorted(os.walk(tmp_path)) == before


def _finished_run(tmp_path) -> Path:
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    train(compose_config(TINY), str(run_dir))
    return run_dir


@pytest.mark.slow
def test_a_rejected_resume_leaves_the_run_as_it_was(tmp_path):
    run_dir = _finished_run(tmp_path)
    (run_dir / "train.log").touch()  # as a run started by train.py has
    before = sorted(os.walk(run_dir))
    result = run_train([f"resume={run_dir}"], tmp_path, timeout=180)  # finished: found before Hydra starts
    assert result.returncode == 2 and "this run already finished" in result.stderr.strip().splitlines()[-1]
    assert sorted(os.walk(run_dir)) == before
    for state in (run_dir / CHECKPOINT_DIR).glob("*/state.pt"):  # every generation: none to fall back on
        state.write_bytes(state.read_bytes()[:100])  # unreadable: found while building, after Hydra started
    before = sorted(os.walk(run_dir))
    result = run_train([f"resume={run_dir}", "collector.total_frames=100"], tmp_path, timeout=180)
    assert result.returncode == 2 and "is unreadable" in result.stderr.strip().splitlines()[-1]
    assert sorted(os.walk(run_dir)) == before  # no .hydra/resume-<date>/ left behind


@pytest.mark.slow
def test_a_run_is_neither_started_over_in_its_directory_nor_trained_by_two_processes(tmp_path):
    run_dir = _finished_run(tmp_path)  # a checkpoint at 60 frames
    before = sorted(os.walk(run_dir))
    result = run_train([*TINY, f"hydra.run.dir={run_dir}"], tmp_path, timeout=180)
    assert result.returncode == 2 and result.stderr.strip().splitlines()[-1] == (
        f"cbdpi: error: hydra.run.dir={str(run_dir)!r}: a run with a checkpoint at 60 frames is there; "
        f"continue it with resume={run_dir}, or give the new run another directory"
    )
    assert sorted(os.walk(run_dir)) == before
    overrides = ["resume=x", "collector.total_frames=80"]
    longer = resume_config(compose_config([*TINY, *overrides]), str(run_dir), overrides)
    with run_lock(str(run_dir), "resume=x"):  # as a process training the run holds it
        result = run_train([f"resume={run_dir}", "collector.total_frames=80"], tmp_path, timeout=180)
        assert result.returncode == 2 and result.stderr.strip().splitlines()[-1] == (
            f"cbdpi: error: resume={str(run_dir)!r}: process {os.getpid()} is training the run in {run_dir} now; "
            "stop it first"
        )
        with pytest.raises(ConfigError, match=f"^resume='r': process {os.getpid()} is training the run in "):
            with run_lock(str(run_dir), "resume='r'"):  # a second holder, even in one process
                pass
    assert sorted(os.walk(run_dir)) == before
    assert train(longer, str(run_dir), resume=True)["frames"] == 80  # the lock went with its holder


@pytest.mark.slow
def test_resume_errors(tmp_path, monkeypatch):
    cfg = compose_config([*TINY, "resume=x"])
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"^resume='x': no such directory$"):
        resume_config(cfg, str(tmp_path / "x"), ["resume=x"])
    (tmp_path / "x").mkdir()
    with pytest.raises(ConfigError, match=r"^resume='x': this directory holds no cbdpi run \(no config.yaml\)$"):
        resume_config(cfg, str(tmp_path / "x"), ["resume=x"])

    run_dir = _finished_run(tmp_path)
    longer = compose_config([*TINY, "resume=x", "collector.total_frames=100"])
    saved = resume_config(longer, str(run_dir), ["resume=x", "collector.total_frames=100"])
    assert saved.collector.total_frames == 100 and saved.critics == 2 and saved.resume is None
    with pytest.raises(ConfigError, match=r"^critics: cannot change when resuming \(resume='x'\); only "):
        resume_config(cfg, str(run_dir), ["resume=x", "critics=4"])
    with pytest.raises(ConfigError, match=r"this run already finished \(60 of 60 frames\); pass collector"):
        train(OmegaConf.merge(saved, {"collector": {"total_frames": 60}}), str(run_dir), resume=True)

    for state in (run_dir / CHECKPOINT_DIR).glob("*/state.pt"):  # every generation: none to fall back on
        state.write_bytes(state.read_bytes()[:100])  # a truncated write
    with pytest.raises(ConfigError, match=r"the checkpoint .* is unreadable \("):
        train(saved, str(run_dir), resume=True)
    (run_dir / CHECKPOINT_DIR / LATEST).unlink()
    with pytest.raises(ConfigError, match=r"no checkpoint there \(expected checkpoints/LATEST\)"):
        train(saved, str(run_dir), resume=True)


class NaNRewardAfter(Transform):
    """Rewards become NaN after ``steps`` steps: a run that breaks mid-way."""

    def __init__(self, steps):
        super().__init__(in_keys=[], out_keys=[])
        self.steps, self.count = steps, 0

    def _step(self, tensordict, next_tensordict):
        self.count += 1
        if self.count > self.steps:
            next_tensordict.set("reward", torch.full_like(next_tensordict.get("reward"), float("nan")))
        return next_tensordict


def nan_reward_pendulum(name, device="cpu", **kwargs):
    return TransformedEnv(GymEnv(name, device=device), NaNRewardAfter(40))


@pytest.mark.slow
def test_nan_stops_the_run_naming_the_term_and_saves_the_last_good_state(tmp_path):
    constructor = f"{__name__}.nan_reward_pendulum"
    cfg = compose_config([*TINY, f"env.constructor={constructor}", "checkpoint.interval=0"])
    with pytest.raises(
        NonFiniteLossError, match=r"^loss_critic became nan during update \d+: .*the last good state"
    ) as e:
        train(cfg, str(tmp_path))
    state = read_state(Path(latest_checkpoint(str(tmp_path))) / "state.pt")
    assert state["updater"]["num_updates"] >= 1  # it learned before it broke, and kept that
    assert all(torch.isfinite(v).all() for v in state["loss"].values() if v.is_floating_point())
    assert f"update {state['updater']['num_updates'] + 1}" in str(e.value)


def test_the_guard_keeps_a_copy_that_later_updates_do_not_touch():
    import numpy as np

    weights, moments, generator = torch.ones(3), [torch.zeros(2)], np.arange(4)
    state = {"w": weights, "optim": {"state": moments, "lr": 0.1, "params": [0, 1]}, "rng": (generator, 7, None)}
    guard = NonFiniteGuard()
    guard.remember(state)
    weights.add_(1)
    moments[0].add_(1)
    generator += 1
    state["optim"]["params"].append(2)
    kept = guard.last_good
    assert kept["w"].tolist() == [1, 1, 1] and kept["optim"]["state"][0].tolist() == [0, 0]
    assert kept["rng"][0].tolist() == [0, 1, 2, 3] and kept["rng"][1:] == (7, None)
    assert kept["optim"]["params"] == [0, 1] and kept["optim"]["lr"] == 0.1


def test_a_non_finite_parameter_is_named():
    net = torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.Linear(2, 1))
    NonFiniteGuard.check(net, 3)
    with torch.no_grad():
        net[0].weight.fill_(1e30)  # finite, though its norm overflows fp32: not an error
    NonFiniteGuard.check(net, 3)
    with torch.no_grad():
        net[1].bias.fill_(float("inf"))
    with pytest.raises(NonFiniteLossError, match=r"^parameter 1.bias became non-finite during update 3"):
        NonFiniteGuard.check(net, 3)


def test_the_documented_error_table_lists_these_errors():
    table = (ROOT / "docs" / "running.md").read_text().split("## Bad input", 1)[1]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    for override, message in BAD_CONFIGS + TYPE_ERRORS + COMMAND_LINE_ERRORS:
        if override == "device=cuda":
            continue
        assert any(f"`{override}`" in row and message.split(": ", 1)[1][:40] in row for row in rows), override
    assert len(rows) >= 10
