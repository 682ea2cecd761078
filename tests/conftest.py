"""Shared fixtures: the swing models (built once per session), a seeded random generator, repo paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from brach_drake.model import SwingModel
from brach_drake.params import DISTURBANCE_ROBOT, PAPER_ROBOT

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def paper_model() -> SwingModel:
    """The swing model of the paper's robot (parsing the plant costs ~0.1 s; share it)."""
    return SwingModel(PAPER_ROBOT)


@pytest.fixture(scope="session")
def disturbance_model() -> SwingModel:
    return SwingModel(DISTURBANCE_ROBOT)


@pytest.fixture
def rng() -> np.random.Generator:
    """A freshly seeded generator per test, so each test's random states are reproducible on their own."""
    return np.random.default_rng(20240601)
