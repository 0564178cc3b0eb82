"""Shared fixtures: the default model and a workspace sample are built once per session."""

from __future__ import annotations

import numpy as np
import pytest

import prru_pin as pp


@pytest.fixture(scope="session")
def clm() -> pp.ClosedLoopModel:
    """The shipped 3-PRRU (read-only: tests never mutate it)."""
    return pp.load_model()


@pytest.fixture(scope="session")
def workspace(clm) -> pp.WorkspaceSamples:
    """60 assembled configurations over the full actuator range (seeded)."""
    return pp.sample_workspace(clm, 60, seed=7, half_range=0.1)


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
