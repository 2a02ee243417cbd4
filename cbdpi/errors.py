"""The errors that stop a run, each with one line saying why (train.py prints it, exit status 2)."""

import json
import sys
from collections.abc import Callable


class ConfigError(ValueError):
    """A setting is invalid. The message starts with the setting's dotted name."""


class NonFiniteLossError(RuntimeError):
    """A loss or a parameter became NaN or infinite: training stops rather than continue on garbage."""


class CheckpointWriteError(RuntimeError):
    """The disk refused a checkpoint (full, a file-size limit): the run stops, and the checkpoints
    written before are intact (train.py exits with ``cbdpi.process.EXIT_WRITE_FAILED``)."""


def first_line(err: BaseException) -> str:
    """An exception's message cut to one line (its type's name when it has none), for an error
    line that names the setting at fault."""
    return (str(err).strip().splitlines() or [type(err).__name__])[0]


# what a NaN or inf in training most often comes from, and so what to try first
NON_FINITE_HINT = "lower the learning rates or check rewards/observations for NaN"


def check_finite(named_tensors, during: str = "") -> None:
    """Raise ``NonFiniteLossError`` naming the first of ``named_tensors`` ((name, tensor) pairs:
    losses or parameters) that holds a NaN or inf: ``"<name> became <value><during>"``, the value
    shown for a scalar, ``non-finite`` for a larger tensor. The one check of every updater and of
    the run's guard."""
    for name, value in named_tensors:
        value = value.detach()
        if not bool(value.isfinite().all()):
            shown = value.item() if value.dim() == 0 else "non-finite"
            raise NonFiniteLossError(f"{name} became {shown}{during}")


def require(condition: bool, setting: str, message: str, value) -> None:
    """A range check: ``ConfigError("<setting>=<value>: <message>")`` unless ``condition``."""
    if not condition:
        raise ConfigError(f"{setting}={value!r}: {message}")


def require_layer_widths(setting: str, widths) -> None:
    sizes = list(widths)
    require(
        len(sizes) >= 1 and all(h >= 1 for h in sizes),
        setting,
        "must be a non-empty list of positive layer widths",
        sizes,
    )


def print_json_line(report: Callable[[], dict]) -> int:
    """A ``python -m cbdpi.<tool>`` command's result: ``report()`` as one JSON line on stdout
    (exit status 0), or the ``ConfigError`` that stopped it as one line on stderr (status 2)."""
    try:
        result = report()
    except ConfigError as err:
        print(f"cbdpi: error: {err}", file=sys.stderr)
        return 2
    print(json.dumps(result), flush=True)
    return 0
