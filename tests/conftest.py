"""Shared fixtures: the circle parameters and task, loaded once per test session."""
from __future__ import annotations

import pytest

from controller.trajectory import CircleTask
from coopfmu.params import load


@pytest.fixture(scope="session")
def params():
    """Default circle parameters (a fresh dict: tests that change values copy or reload)."""
    return load("circle")


@pytest.fixture(scope="session")
def task(params):
    return CircleTask(params)
