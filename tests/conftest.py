"""Shared fixtures: a seeded rng, and the path to the real data sets (skip when absent)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture
def shared_data() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"real data sets not present at {DATA}")
    return DATA


def data_dir(name: str) -> Path:
    """A data set folder under ../shared/data, or skip the test with the reason."""
    path = DATA / name
    if not path.is_dir():
        pytest.skip(f"real data set {name!r} not present at {path}")
    return path
