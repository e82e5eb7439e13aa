"""last.ckpt is the latest state, written atomically; failed starts and failed writes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import torch

from robustloc.training.run import run
from tests.helpers import run_hydra_app
from tests.training.test_run import TINY, _cfg, _results

pytestmark = pytest.mark.usefixtures("one_thread")

# 11 training batches an epoch on the tiny scene; one validation at step 5.
LATE = ["trainer.max_epochs=10", "trainer.val_check_interval=5",
        "trainer.check_val_every_n_epoch=null", "trainer.limit_val_batches=1",
        "trainer.num_sanity_val_steps=0", "test=false",
        "callbacks.last_checkpoint.every_n_train_steps=3"]


def _step(path: Path) -> int:
    return torch.load(path, map_location="cpu", weights_only=True)["global_step"]


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())} if folder.is_dir() else {}


def test_last_ckpt_holds_the_final_step_whatever_the_best(tiny_root, tmp_path):
    run(_cfg(tiny_root, tmp_path, *LATE, "trainer.max_steps=7"))
    res = _results(tmp_path)
    ckpts = tmp_path / "checkpoints"
    assert Path(res["best_ckpt"]).name == "best-epoch000-step0000005.ckpt"
    assert res["last_ckpt"] == str(ckpts / "last.ckpt")
    assert _step(ckpts / "last.ckpt") == 7
    assert sorted(p.name for p in ckpts.iterdir()) == ["best-epoch000-step0000005.ckpt",
                                                       "last.ckpt"]


def test_failed_setup_writes_no_checkpoint_and_keeps_the_old_one(tiny_root, tmp_path):
    run(_cfg(tiny_root, tmp_path, *LATE, "trainer.max_steps=4"))
    ckpts = tmp_path / "checkpoints"
    before = _files(ckpts)
    assert _step(ckpts / "last.ckpt") == 4
    # A resume whose data setup fails (n_frames must be odd) keeps the folder byte for byte.
    with pytest.raises(ValueError, match="n_frames"):
        run(_cfg(tiny_root, tmp_path, *LATE, "trainer.max_steps=8", "data.n_frames=4",
                 f"ckpt_path={ckpts / 'last.ckpt'}"))
    assert _files(ckpts) == before
    # A fresh run that fails before its first step writes nothing at all.
    fresh = tmp_path / "fresh"
    with pytest.raises(ValueError, match="n_frames"):
        run(_cfg(tiny_root, fresh, *LATE, "trainer.max_steps=8", "data.n_frames=4"))
    assert _files(fresh / "checkpoints") == {}


def _train_command() -> list[str]:
    script = Path(sys.executable).with_name("robustloc-train")
    return [str(script)] if script.is_file() else [sys.executable, "-m",
                                                    "robustloc.training.train"]


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.is_file():
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


# A real process receiving the signal mid-training, end to end (slow: a Lightning start-up per
# case); the in-process peers are tests/test_faults.py's SIGUSR1 and signal-during-setup cases.
@pytest.mark.slow
@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGUSR1], ids=["SIGTERM", "SIGUSR1"])
def test_signal_saves_last_ckpt_records_preempted_and_exits_non_zero(tiny_root, tmp_path, stop):
    ckpts = tmp_path / "checkpoints"
    cmd = [*_train_command(), f"data_root={tiny_root}", *TINY, "trainer.max_steps=100000",
           "trainer.max_epochs=100000", "trainer.limit_val_batches=0", "test=false",
           "callbacks.last_checkpoint.every_n_train_steps=3", f"run_dir={tmp_path}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(ckpts / "last.ckpt", proc)  # training runs: step 3 is saved
        proc.send_signal(stop)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 128 + stop, err[-3000:]
    res = _results(tmp_path)
    assert res["status"] == "preempted"
    step = _step(ckpts / "last.ckpt")
    assert res["error"] == f"preempted by {stop.name} at step {step}"
    assert res["last_ckpt"] == str(ckpts / "last.ckpt")
    assert f"robustloc: preempted by {stop.name} at step {step}" in out


def test_unwritable_checkpoint_stops_at_once_with_one_line(tiny_root, tmp_path, capfd):
    from robustloc.training.train import main

    # A file where the checkpoint folder should be: no write can succeed, even as root.
    (tmp_path / "checkpoints").write_text("not a folder\n")
    status = run_hydra_app(main, f"data_root={tiny_root}", *TINY, "trainer.max_steps=6",
                           "trainer.limit_val_batches=0",
                           "callbacks.last_checkpoint.every_n_train_steps=2",
                           f"run_dir={tmp_path}", cwd=tmp_path)
    err = capfd.readouterr().err
    assert status == 1
    last_line = err.strip().splitlines()[-1]
    assert last_line.startswith(f"robustloc: {tmp_path / 'checkpoints' / 'last.ckpt'}: "
                                "cannot write the checkpoint ("), err[-3000:]
    assert "Traceback" not in err
    res = _results(tmp_path)
    assert res["status"] == "failed" and "cannot write the checkpoint" in res["error"]
    assert res["test"] is None
    # Stopped at the first save, at the end of step 2 of 6 (before that step's row was logged).
    logged = pd.read_csv(tmp_path / "csv" / "metrics.csv").dropna(subset=["train/loss"])
    assert logged["step"].max() < 2
