"""Bad input generated rather than listed (Hypothesis): any value of any setting, of the wrong type
or out of range, is either accepted or refused with one line naming a setting, never an exception
of another kind. The checks run in-process (``validate_config``, ``check_command_line``), as
train.py calls them before anything is built."""

import copy
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from omegaconf import OmegaConf

from cbdpi.command_line import check_command_line
from cbdpi.config import ALGOS, validate_config
from cbdpi.errors import ConfigError
from conftest import compose_config
from train import CONFIG_DIR


def _leaves(node, prefix: str = "") -> list[str]:
    if isinstance(node, dict):
        return [leaf for key, value in node.items() for leaf in _leaves(value, f"{prefix}{key}.")]
    return [prefix[:-1]]


CONFIGS = {algo: OmegaConf.to_container(compose_config([f"algo={algo}"])) for algo in ALGOS}
SETTINGS = {algo: _leaves(cfg) for algo, cfg in CONFIGS.items()}

NUMBERS = st.one_of(
    st.integers(min_value=-3, max_value=3),  # around the bounds most ranges have
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=False),  # tune_cpu flushes denormals
)
VALUES = st.one_of(
    NUMBERS,
    st.booleans(),
    st.none(),
    st.text(max_size=8),
    st.lists(st.one_of(NUMBERS, st.text(max_size=3), st.none()), max_size=3),
    st.dictionaries(st.text(max_size=3), NUMBERS, max_size=2),
)
# what a command line can hold: numbers, words, lists, null, interpolations
COMMAND_LINE_VALUES = st.one_of(
    st.sampled_from(["-1", "0", "1e400", "nan", "-inf", "2.5", "null", "[]", "[0]", "[-1,2]", "{}", "x", "${nope}"]),
    NUMBERS.map(str),
    st.text(alphabet="abcxyz019-._", min_size=1, max_size=6),
)

# One line naming a setting: `setting=value: reason` or `setting: reason` (a key Hypothesis made up
# inside a mapping may hold any character)
ONE_LINE = re.compile(r"^[a-z_][a-z_0-9]*(\.[^=\s]+|\[\d+\])*[=:]")


def _assert_one_line(err: ConfigError) -> None:
    message = str(err)
    assert "\n" not in message and ONE_LINE.match(message), message


def _set(cfg: dict, setting: str, value) -> None:
    *parents, key = setting.split(".")
    for part in parents:
        cfg = cfg[part]
    cfg[key] = value


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_value_of_any_setting_is_accepted_or_one_line(data):
    algo = data.draw(st.sampled_from(ALGOS), label="algo")
    setting = data.draw(st.sampled_from(SETTINGS[algo]), label="setting")
    value = data.draw(VALUES, label="value")
    cfg = copy.deepcopy(CONFIGS[algo])
    _set(cfg, setting, value)
    try:
        validate_config(cfg)
    except ConfigError as err:
        _assert_one_line(err)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_any_command_line_value_is_accepted_or_one_line(data):
    setting = data.draw(st.sampled_from([s for s in SETTINGS["cbdpi"] if s != "resume"]), label="setting")
    value = data.draw(COMMAND_LINE_VALUES, label="value")
    try:
        check_command_line(["env=Pendulum-v1", f"{setting}={value}"], CONFIG_DIR)
    except ConfigError as err:
        _assert_one_line(err)


def test_a_section_given_a_value_that_is_not_a_mapping_is_one_line_naming_it():
    # found by the property above: OmegaConf's own error names no setting
    cfg = copy.deepcopy(CONFIGS["cbdpi"])
    cfg["sac"] = []
    with pytest.raises(ConfigError, match=r"^sac=\[\]: Cannot merge DictConfig with ListConfig$"):
        validate_config(cfg)
    with pytest.raises(
        ConfigError, match=r"^algo=5: must be one of cbdpi, crossq, sac, sac_zoo, td3, tqc \(conf/algo/\)$"
    ):
        check_command_line(["algo=5"], CONFIG_DIR)  # Hydra's own error is a ValueError
