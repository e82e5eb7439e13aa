"""Shared fixtures. The real RobotCar trajectories are read in place from ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

REPO_ROOT = Path(__file__).resolve().parents[1]


def _shared_dir() -> Path:
    return Path(os.environ.get("ROBUSTLOC_SHARED", REPO_ROOT.parent / "shared"))


@pytest.fixture(scope="session")
def robotcar_poses_dir() -> Path:
    """The folder of real RobotCar ``*_tR.txt`` / ``*_tq.txt`` trajectories (never copied)."""
    path = _shared_dir() / "data" / "robotcar_poses"
    if not path.is_dir():
        pytest.skip(f"real RobotCar trajectories not found at {path} (set ROBUSTLOC_SHARED)")
    return path


@pytest.fixture(scope="module")
def one_thread():
    """One torch thread for a module (``pytestmark = pytest.mark.usefixtures("one_thread")``):
    its small tensor operations gain nothing from threads, and on shared cores OpenMP's spinning
    threads make them several times slower. The previous setting is restored."""
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(saved)
