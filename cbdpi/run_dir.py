"""A run directory's bookkeeping, without loading anything: the pointer to its newest
checkpoint and that checkpoint's frame count, the lock held by the process training it, and the
checks a command line gets before a run starts or resumes there. Free of torch, so that
``train.py`` answers a bad command line before torch loads; ``cbdpi.checkpoint`` writes and
reads the checkpoints themselves."""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import time
from collections.abc import Mapping
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException

from cbdpi.config import omegaconf_error_message
from cbdpi.errors import ConfigError

try:
    import fcntl
except ImportError:  # not POSIX: runs are not locked
    fcntl = None

CHECKPOINT_DIR = "checkpoints"
LATEST = "LATEST"  # the file naming the newest complete checkpoint (cbdpi.checkpoint's layout)
LOCK_FILE = "run.lock"  # held (flock) by the process training the run; holds its pid


def generation_key(name: str) -> tuple[int, int] | None:
    """The order of a checkpoint folder's name among a run's generations, ``(frames, copy)``
    (``000000040_1``: a second checkpoint at frame 40), or None where ``name`` is not one."""
    frames, _, copy = name.partition("_")
    if len(frames) != 9 or not frames.isdigit() or not (copy == "" or copy.isdigit()):
        return None
    return int(frames), int(copy or 0)


def latest_checkpoint(run_dir: str) -> str | None:
    """The folder of the newest complete checkpoint of a run, or None."""
    pointer = os.path.join(run_dir, CHECKPOINT_DIR, LATEST)
    if not os.path.isfile(pointer):
        return None
    with open(pointer) as f:
        folder = os.path.join(run_dir, CHECKPOINT_DIR, f.read().strip())
    return folder if os.path.isdir(folder) else None


@contextlib.contextmanager
def run_lock(run_dir: str, setting: str):
    """Hold the run directory's lock while a process trains it: a second process resuming (or
    starting) the same run would write the same checkpoints, buffer and logs. The kernel releases
    the lock when the process dies, so a killed run leaves nothing to clean up. A ``ConfigError``
    naming ``setting`` where another process holds it."""
    if fcntl is None:
        yield
        return
    os.makedirs(run_dir, exist_ok=True)
    fd = os.open(os.path.join(run_dir, LOCK_FILE), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        for attempt in range(20):  # a check of running_pid holds a shared lock for an instant
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if attempt == 19:
                    raise in_flight_error(run_dir, setting, _read_pid(fd)) from None
                time.sleep(0.05)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(fd)  # releases the lock


def running_pid(run_dir: str) -> int | None:
    """The pid of the process training the run in ``run_dir`` now (0 where it is unknown), or
    None where none is."""
    path = os.path.join(run_dir, LOCK_FILE)
    if fcntl is None or not os.path.isfile(path):
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return None
    except BlockingIOError:
        return _read_pid(fd)
    finally:
        os.close(fd)


def _read_pid(fd: int) -> int:
    text = os.pread(fd, 32, 0).decode(errors="replace").strip()
    return int(text) if text.isdigit() else 0


def in_flight_error(run_dir: str, setting: str, pid: int) -> ConfigError:
    who = f"process {pid}" if pid else "another process"
    return ConfigError(f"{setting}: {who} is training the run in {run_dir} now; stop it first")


def check_not_in_flight(run_dir: str, setting: str) -> None:
    pid = running_pid(run_dir)
    if pid is not None:
        raise in_flight_error(run_dir, setting, pid)


def check_fresh_run_dir(run_dir: str) -> None:
    """A new run must not start in the directory of another: its logs would be appended to that
    run's and its checkpoints mixed with them."""
    setting = f"hydra.run.dir={run_dir!r}"
    check_not_in_flight(run_dir, setting)
    if latest_checkpoint(run_dir) is not None:
        frames = checkpoint_frames(run_dir)
        at = f" at {frames} frames" if frames is not None else ""
        raise ConfigError(
            f"{setting}: a run with a checkpoint{at} is there; continue it with resume={run_dir}, "
            "or give the new run another directory"
        )


def no_checkpoint_error(run_dir: str) -> ConfigError:
    return ConfigError(f"resume={run_dir!r}: no checkpoint there (expected {CHECKPOINT_DIR}/{LATEST})")


def finished_error(run_dir: str, frames: int, total_frames: int) -> ConfigError:
    return ConfigError(
        f"resume={run_dir!r}: this run already finished ({frames} of {total_frames} frames); "
        "pass collector.total_frames=<more> to extend it"
    )


def checkpoint_frames(run_dir: str) -> int | None:
    """The frame count of a run's newest checkpoint, read from its folder's name (nothing is
    loaded); None where the run has no checkpoint."""
    folder = latest_checkpoint(run_dir)
    if folder is None:
        return None
    key = generation_key(os.path.basename(folder))
    return key[0] if key is not None else None


def check_resumable(run_dir: str, total_frames: int) -> None:
    """What resuming needs that is cheap to check before anything is built: a checkpoint and
    frames left to run."""
    if latest_checkpoint(run_dir) is None:
        raise no_checkpoint_error(run_dir)
    check_not_in_flight(run_dir, f"resume={run_dir!r}")
    frames = checkpoint_frames(run_dir)
    if frames is not None and frames >= total_frames:
        raise finished_error(run_dir, frames, total_frames)


class RunFinished(Exception):
    """``resume=auto`` found a finished run in the directory: nothing to train (not an error)."""


def auto_resume_action(run_dir: str) -> str:
    """What ``resume=auto`` does in ``run_dir``: ``"start"`` where there is no checkpoint (a
    new directory, or an attempt that saved none), else ``"continue"`` (see ``check_unfinished``)."""
    check_not_in_flight(run_dir, f"resume=auto ({run_dir})")
    return "start" if latest_checkpoint(run_dir) is None else "continue"


def check_unfinished(run_dir: str, total_frames: int) -> None:
    """Raise ``RunFinished`` (one line saying so) where the run's checkpoint has ``total_frames``
    or more."""
    frames = checkpoint_frames(run_dir)
    if frames is not None and frames >= total_frames:
        raise RunFinished(
            f"{run_dir}: finished ({frames} of {total_frames} frames), nothing to train; "
            "pass collector.total_frames=<more> to extend it"
        )


def evaluation_objective(eval_returns) -> float | None:
    """The value a hyper-parameter study maximises: the mean of a run's evaluation returns, the
    area under its evaluation curve per evaluation. It rewards learning early as well as
    learning well (the sample efficiency the paper claims), and averages over several
    evaluations, which one last evaluation would not. None where nothing was evaluated."""
    values = [value for _, value in eval_returns if value is not None]
    return sum(values) / len(values) if values else None


# Settings a resumed run may change: how long it runs and how it uses the machine. Anything else
# would make the resumed run a different experiment than the one its checkpoint belongs to.
RESUME_OVERRIDES = (
    "resume",
    "collector.total_frames",
    "threads",
    "compile",
    "device",
    "checkpoint.interval",
    "checkpoint.keep",
    "eval.interval",
    "eval.episodes",
)


def resume_config(cfg: Mapping, run_dir: str, overrides: list[str]):
    """The configuration of the run in ``run_dir`` (its saved ``config.yaml``), with the command
    line's ``overrides`` applied where they are in ``RESUME_OVERRIDES``; a clear error otherwise.

    The saved values are merged onto ``cfg`` (the composed configuration, typed by the schema):
    they are type-checked, and a setting the run's version of cbdpi did not have yet takes the
    value it has now."""
    given = cfg.resume
    if not os.path.isdir(run_dir):
        raise ConfigError(f"resume={given!r}: no such directory")
    path = os.path.join(run_dir, "config.yaml")
    if not os.path.isfile(path):
        raise ConfigError(f"resume={given!r}: this directory holds no cbdpi run (no config.yaml)")
    try:
        saved = OmegaConf.load(path)
    except Exception as err:
        raise ConfigError(f"resume={given!r}: config.yaml is unreadable ({str(err).splitlines()[0]})") from None
    for override in overrides:
        key = override.split("=", 1)[0].lstrip("+~")
        if key.startswith("hydra"):
            continue
        if key not in RESUME_OVERRIDES:
            allowed = ", ".join(RESUME_OVERRIDES[1:])
            raise ConfigError(f"{key}: cannot change when resuming (resume={given!r}); only {allowed} can")
    try:
        resumed = OmegaConf.merge(cfg, saved)
    except OmegaConfBaseException as err:
        raise ConfigError(f"resume={given!r}: its config.yaml does not fit ({omegaconf_error_message(err)})") from None
    for override in overrides:
        key = override.split("=", 1)[0].lstrip("+~")
        if key in RESUME_OVERRIDES and key != "resume":
            OmegaConf.update(resumed, key, OmegaConf.select(cfg, key))
    return resumed


# Set by train.py itself, not by the user: differs between the launches of one run.
IGNORED_DIFFERENCES = ("logger.wandb.group",)


def _flatten(node, prefix: str = "") -> dict:
    if isinstance(node, dict):
        flat = {}
        for key, value in node.items():
            flat.update(_flatten(value, f"{prefix}{key}."))
        return flat
    return {prefix[:-1]: node}


def config_differences(saved: Mapping, cfg: Mapping) -> list[str]:
    """The settings where ``cfg`` differs from a run's ``saved`` configuration, as
    ``setting=<asked> (run: <saved>)``, leaving out the ones a resume may change
    (``RESUME_OVERRIDES``) and settings the saved run's version of cbdpi did not have."""
    old = _flatten(OmegaConf.to_container(saved, resolve=True))
    new = _flatten(OmegaConf.to_container(cfg, resolve=True))
    allowed = (*RESUME_OVERRIDES, *IGNORED_DIFFERENCES)
    if new.get("label") is None:  # not given: derived from the other settings, which are compared
        allowed = (*allowed, "label")
    differences = []
    for key in sorted(old.keys() & new.keys()):
        if old[key] != new[key] and not any(key == a or key.startswith(a + ".") for a in allowed):
            differences.append(f"{key}={new[key]!r} (run: {old[key]!r})")
    return differences


def saved_label(run_dir: str) -> str | None:
    """The label the run in ``run_dir`` was saved with (its ``config.yaml``)."""
    return OmegaConf.select(OmegaConf.load(os.path.join(run_dir, "config.yaml")), "label", default=None)


def auto_resume_config(cfg: Mapping, run_dir: str) -> tuple[DictConfig, bool]:
    """``resume=auto`` in ``run_dir``: the configuration to train and whether it resumes.
    Raises ``RunFinished`` for a finished run, ``ConfigError`` naming every setting that differs
    from the run in the directory (nothing is changed then)."""
    if auto_resume_action(run_dir) == "start":
        return cfg, False
    path = os.path.join(run_dir, "config.yaml")
    try:
        saved = OmegaConf.load(path)
    except Exception as err:
        raise ConfigError(f"resume=auto: {path} is unreadable ({str(err).splitlines()[0]})") from None
    differences = config_differences(saved, cfg)
    if differences:
        raise ConfigError(
            f"resume=auto: the run in {run_dir} has other settings: {'; '.join(differences)}; "
            f"give this configuration another directory, or continue that run with resume={run_dir}"
        )
    check_unfinished(run_dir, OmegaConf.select(cfg, "collector.total_frames"))
    return cfg, True


# Hydra's bookkeeping in a run directory: what a run that was rejected at start holds, and so
# what removing it loses nothing of.
HYDRA_FILES = {"config.yaml", "hydra.yaml", "overrides.yaml"}

# directory -> the outermost directory Hydra will create for it (itself or a parent), for each
# directory of this run that did not exist before Hydra started it
_created: dict[str, str] = {}


def _note_if_new(path: str) -> None:
    path = os.path.abspath(path)
    outermost = None
    probe = path
    while not os.path.exists(probe):
        outermost, probe = probe, os.path.dirname(probe)
    if outermost is not None:
        _created.setdefault(path, outermost)


class NoteNewDirectories(Callback):
    """Hydra calls ``on_run_start`` after composing the configuration and before it creates the
    run directory: note which of the run's directories (``hydra.run.dir``, its
    ``hydra.output_subdir``) this process is about to create, for ``discard_new_directories``."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        run_dir = str(config.hydra.run.dir)  # resolving caches ${now:}: Hydra then gets the same path
        _note_if_new(run_dir)
        # output_subdir reads the run's directory (train.py's hydra_subdir resolver), which Hydra
        # sets a moment later to this same value
        with open_dict(config.hydra.runtime):
            config.hydra.runtime.output_dir = os.path.abspath(run_dir)
        if config.hydra.output_subdir is not None:
            _note_if_new(os.path.join(run_dir, str(config.hydra.output_subdir)))


def discard_new_directories(run_dir: str, log_name: str) -> None:
    """Remove what Hydra created for a run rejected at start: the run directory if this process
    created it and it holds nothing but Hydra's bookkeeping (the output subdir with
    ``HYDRA_FILES``, the job's log ``log_name``, the run's lock file); else only the output subdirs this process
    created (a resumed run's ``.hydra/resume-<date>``). A directory that existed before, or that
    holds anything else, is left as it is."""
    run_dir = os.path.abspath(run_dir)
    subdirs = [path for path in _created if path.startswith(run_dir + os.sep)]
    if not all(_holds_only(path, HYDRA_FILES) for path in subdirs):
        return
    if run_dir in _created:
        created = {log_name, LOCK_FILE} | {os.path.relpath(p, run_dir).split(os.sep)[0] for p in subdirs}
        if _holds_only(run_dir, created):
            _close_file_logs(run_dir)
            shutil.rmtree(run_dir)
            _remove_empty_parents(run_dir, _created[run_dir])
        return
    for path in subdirs:
        shutil.rmtree(path)
        _remove_empty_parents(path, _created[path])


def discard_resume_subdir(run_dir: str, output_subdir: str | None) -> None:
    """Remove the ``.hydra/resume-<time>`` folder Hydra made for a multirun job that continued
    nothing (a finished run, a rejected configuration): in a multirun, Hydra makes a job's
    directories before any callback sees them, so ``discard_new_directories`` cannot know them."""
    if not output_subdir or not os.path.basename(str(output_subdir)).startswith("resume-"):
        return
    path = os.path.join(run_dir, str(output_subdir))
    if _holds_only(path, HYDRA_FILES):
        shutil.rmtree(path)


def _holds_only(path: str, names: set[str]) -> bool:
    return os.path.isdir(path) and set(os.listdir(path)) <= names


def _remove_empty_parents(path: str, outermost: str) -> None:
    while path != outermost:
        path = os.path.dirname(path)
        try:
            os.rmdir(path)  # only if empty: another run may have put something there meanwhile
        except OSError:
            return


def _close_file_logs(folder: str) -> None:
    root = logging.getLogger()
    for handler in list(root.handlers):
        if isinstance(handler, logging.FileHandler) and handler.baseFilename.startswith(folder + os.sep):
            root.removeHandler(handler)
            handler.close()
