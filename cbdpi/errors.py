"""The errors that stop a run, each with one line saying why (train.py prints it, exit status 2)."""


class ConfigError(ValueError):
    """A setting is invalid. The message starts with the setting's dotted name."""


class NonFiniteLossError(RuntimeError):
    """A loss or a parameter became NaN or infinite: training stops rather than continue on garbage."""
