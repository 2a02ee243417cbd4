"""Continuous BDPI from TorchRL parts."""

# Registers the configuration's schema (``base_config``, extended by conf/config.yaml) with Hydra's
# ConfigStore, so that composing conf/ works from anything that imports cbdpi.
from cbdpi import config as _config  # noqa: F401
