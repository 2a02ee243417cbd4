"""The installed package: a non-editable ``pip install .`` must carry every subpackage."""

import pytest
from setuptools import find_packages

from conftest import ROOT


def test_the_package_list_covers_every_python_folder_under_cbdpi():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    if isinstance(packages, list):  # listed by name
        packaged = set(packages)
    else:  # [tool.setuptools.packages.find]
        packaged = set(find_packages(where=ROOT, include=packages["find"]["include"]))
    folders = {".".join(path.parent.relative_to(ROOT).parts) for path in (ROOT / "cbdpi").rglob("*.py")}
    assert folders <= packaged, f"not installed by a non-editable install: {sorted(folders - packaged)}"
