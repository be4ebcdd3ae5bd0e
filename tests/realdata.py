"""The measured datasets for the tests (docs/data.md): the data directory ($ACCPLAT_DATA, else the shared copy
beside the project), and a file of it or a skip that says how to get it."""

import os
from pathlib import Path

import pytest

from accplat import data


def root() -> Path:
    """Where the tests look for the datasets."""
    env = os.environ.get(data.ENV)
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "realdata"


def real(dataset: str, name: str = "") -> Path:
    """A dataset's file (or, without a name, its folder), or a skip naming the command that fetches it."""
    path = root() / dataset / name if name else root() / dataset
    if not path.exists():
        pytest.skip(data.needs_data(dataset))
    return path
