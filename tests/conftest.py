"""Shared fixtures.

Optional inputs that a clone does not have are read in place, never copied, from the paths that
environment variables name; tests that need them skip and say which variable enables them:

- ``ROBUSTLOC_ROBOTCAR_POSES``: a folder of real RobotCar ``<traversal>_tR.txt`` / ``_tq.txt``
  trajectories (from the RobotCar download or the RobustLoc authors' processed package);
- ``ROBUSTLOC_PAPER_TEX``: the LaTeX source of the RobustLoc paper (AAAI 2023), for the tests
  that check the published numbers and splits against it.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from tests.helpers import train_tiny_run, write_tiny_scene

if os.environ.get("PYTEST_XDIST_WORKER"):
    # One process per core under pytest-xdist: a second torch thread in each (and in the
    # commands the tests start) would only make two workers contend for the same two cores.
    os.environ["OMP_NUM_THREADS"] = "1"
    torch.set_num_threads(1)


def _env_path(variable: str, what: str, kind: str) -> Path:
    value = os.environ.get(variable)
    if not value:
        pytest.skip(f"{what}: set {variable} to enable")
    path = Path(value)
    if not (path.is_dir() if kind == "dir" else path.is_file()):
        pytest.fail(f"{variable}={value}: no such {'folder' if kind == 'dir' else 'file'}")
    return path


@pytest.fixture(scope="session")
def robotcar_poses_dir() -> Path:
    """The folder of real RobotCar ``*_tR.txt`` / ``*_tq.txt`` trajectories (never copied)."""
    return _env_path("ROBUSTLOC_ROBOTCAR_POSES", "real RobotCar trajectories", "dir")


@pytest.fixture(scope="session")
def paper_tex() -> str:
    """The text of the paper's LaTeX source."""
    return _env_path("ROBUSTLOC_PAPER_TEX", "the paper's LaTeX source", "file").read_text()


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory) -> Path:
    """A tiny prepared ``synth_loop`` (:func:`tests.helpers.write_tiny_scene`), shared."""
    return write_tiny_scene(tmp_path_factory.getbasetemp() / "tiny_data")


@pytest.fixture(scope="session")
def tiny_run(tiny_root, tmp_path_factory) -> Path:
    """A run folder of a tiny RobustLoc trained two steps on ``tiny_root``
    (:func:`tests.helpers.train_tiny_run`): ``results.json``, ``checkpoints/``, ``.hydra/``."""
    return train_tiny_run(tiny_root, tmp_path_factory.mktemp("tiny_run"))


@pytest.fixture(scope="session")
def tiny_synthetic(tmp_path_factory) -> Path:
    """A prepared root with the first 6 frames of ``synth_loop/test_a`` rendered at 32 px."""
    from robustloc.data.synthetic import generate_scene

    root = tmp_path_factory.mktemp("tiny_synthetic")
    saved = torch.get_num_threads()
    try:
        generate_scene(root, "synth_loop", 32, sequences=["test_a"], max_frames=6, workers=0,
                       device="cpu", progress=False)
    finally:
        torch.set_num_threads(saved)
    return root


@pytest.fixture(scope="module")
def one_thread():
    """One torch thread for a module (``pytestmark = pytest.mark.usefixtures("one_thread")``):
    its small tensor operations gain nothing from threads, and on shared cores OpenMP's spinning
    threads make them several times slower. The previous setting is restored."""
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(saved)
