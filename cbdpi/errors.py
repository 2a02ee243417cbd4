"""The errors that stop a run, each with one line saying why (train.py prints it, exit status 2)."""


class ConfigError(ValueError):
    """A setting is invalid. The message starts with the setting's dotted name."""


class NonFiniteLossError(RuntimeError):
    """A loss or a parameter became NaN or infinite: training stops rather than continue on garbage."""


def first_line(err: BaseException) -> str:
    """An exception's message cut to one line (its type's name when it has none), for an error
    line that names the setting at fault."""
    return (str(err).strip().splitlines() or [type(err).__name__])[0]
