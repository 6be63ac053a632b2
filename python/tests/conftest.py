"""Shared fixtures: the repository's paths, the amg binary, seeded answers."""

import os
import pathlib

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
CAMPUS = ROOT / "examples" / "campus"


@pytest.fixture(scope="session")
def amg_bin():
    """The amg binary the test command built (AMG_BIN overrides)."""
    path = pathlib.Path(os.environ.get("AMG_BIN", ROOT / "target" / "release" / "amg"))
    if not path.exists():
        pytest.fail(f"{path} is missing: build it first (cargo build --release)")
    return path


@pytest.fixture(scope="session")
def campus():
    return CAMPUS


def answers(seed, n, extent, crowd=((30.0, 30.0, 8.0),)):
    """n answers uniform over [0, extent]², crowd inside the given discs (x, y, r)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, extent[0], n)
    y = rng.uniform(0, extent[1], n)
    lab = np.zeros(n)
    for cx, cy, r in crowd:
        lab[(x - cx) ** 2 + (y - cy) ** 2 < r * r] = 1.0
    return x, y, lab
