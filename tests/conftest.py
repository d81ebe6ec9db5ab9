"""Shared fixtures: robots are loaded once per test session; the headless browser."""

from __future__ import annotations

import os

import numpy as np
import pytest

from sotseq.browser import find_chromium
from sotseq.robot import RobotModel, load_robot


@pytest.fixture(scope="session")
def talos() -> RobotModel:
    """Talos with its legs locked in the half-sitting pose: the 20-DOF upper body."""
    full = load_robot("talos")
    return load_robot("talos", [n for n in full.joint_names if n.startswith("leg")])


@pytest.fixture(scope="session")
def panda() -> RobotModel:
    """Franka Panda arm with its fingers."""
    return load_robot("panda")


@pytest.fixture()
def rng() -> np.random.Generator:
    """A seeded generator: every test is reproducible."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def chromium() -> str:
    """The Chromium binary; skips without one, unless ``SOTSEQ_REQUIRE_BROWSER=1``."""
    exe = find_chromium()
    if exe is None:
        message = "Chromium not found (Debian/Ubuntu: apt-get install -y chromium)"
        if os.environ.get("SOTSEQ_REQUIRE_BROWSER") == "1":
            pytest.fail(f"SOTSEQ_REQUIRE_BROWSER=1 but {message}", pytrace=False)
        pytest.skip(message)
    return exe
