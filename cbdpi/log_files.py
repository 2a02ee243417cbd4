"""A run's CSV log files (TorchRL's CSV logger's scalars, ``episodes.csv``) as a continued run
finds them: the rows the stopped process wrote after the checkpoint the run continues from are
dropped, so that the files read as one run, each step once."""

from __future__ import annotations

import os


def rewind_csv(path: str, frames: int) -> None:
    """Drop the rows of the CSV file ``path`` past step ``frames`` (its first column)."""
    if not os.path.isfile(path):
        return
    with open(path) as f:
        lines = f.readlines()
    kept = [line for line in lines if not _after(line, frames)]
    if len(kept) != len(lines):
        with open(path + ".tmp", "w") as f:
            f.writelines(kept)
        os.replace(path + ".tmp", path)


def rewind_csv_logs(log_dir: str, frames: int) -> None:
    """``rewind_csv`` every CSV file under ``log_dir``. TorchRL's ``CSVLogger`` appends to these."""
    for dirpath, _, files in os.walk(log_dir):
        for file in files:
            if file.endswith(".csv"):
                rewind_csv(os.path.join(dirpath, file), frames)


def _after(line: str, frames: int) -> bool:
    if not line.endswith("\n"):  # the last row, half written when the process died
        return True
    try:
        return float(line.split(",", 1)[0]) > frames
    except ValueError:  # a header
        return False
