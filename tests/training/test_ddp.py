"""Data-parallel training on the CPU: two gloo processes through ``robustloc-train`` and
``robustloc fit``, scored like a single process scores the same checkpoint."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from robustloc.training.lightning_cli import run_cli
from robustloc.training.run import run
from tests.training.test_run import TINY, _cfg

pytestmark = pytest.mark.usefixtures("one_thread")


def _train_command() -> list[str]:
    script = Path(sys.executable).with_name("robustloc-train")
    return [str(script)] if script.is_file() else [sys.executable, "-m",
                                                    "robustloc.training.train"]


@pytest.mark.slow
def test_two_cpu_processes_validate_and_test_like_one(tiny_root, tmp_path):
    run_dir = tmp_path / "ddp"
    # trainer=ddp as documented, with no sync_batchnorm override: CPU processes cannot sync it.
    cmd = [*_train_command(), f"data_root={tiny_root}", *TINY, "trainer=ddp",
           "trainer.accelerator=cpu", "trainer.devices=2", "trainer.max_steps=2",
           "trainer.val_check_interval=1", "trainer.check_val_every_n_epoch=null",
           "trainer.num_sanity_val_steps=0", f"run_dir={run_dir}"]
    env = {**os.environ, "HYDRA_FULL_ERROR": "1", "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    ddp = json.loads((run_dir / "results.json").read_text())
    assert ddp["status"] == "ok" and ddp["best_ckpt"]
    # The same checkpoint evaluated by one process: every validation and test frame counts
    # once in both (4 validation and 48 test frames split evenly between the two processes).
    single_dir = tmp_path / "single"
    run(_cfg(tiny_root, single_dir, f"ckpt_path={ddp['best_ckpt']}"), mode="eval")
    single = json.loads((single_dir / "results.json").read_text())
    # The test reports more than validation (the recall of every threshold family and its AUC).
    assert set(ddp["test"]) >= set(ddp["val"]) >= {"t_mean", "t_median", "r_mean", "r_median"}
    for split in ("val", "test"):
        assert ddp[split] == pytest.approx(single[split], rel=1e-12, abs=1e-12), split
    assert set(ddp["test_per_sequence"]) == set(single["test_per_sequence"]) == {"test_a",
                                                                                  "test_b"}
    for name, metrics in ddp["test_per_sequence"].items():
        assert metrics == pytest.approx(single["test_per_sequence"][name], rel=1e-12), name


@pytest.mark.slow
def test_lightning_cli_fit_with_two_cpu_processes_validates_like_one(tiny_root, tmp_path):
    out = tmp_path / "run"
    config = _cli_config(tiny_root, out)
    script = Path(sys.executable).with_name("robustloc")
    launcher = [str(script)] if script.is_file() else [
        sys.executable, "-m", "robustloc.training.lightning_cli"]
    cmd = [*launcher, "fit", "--config", str(config), "--trainer.strategy", "ddp",
           "--trainer.devices", "2"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    [last] = out.rglob("last.ckpt")
    [metrics] = out.rglob("metrics.csv")
    logged = pd.read_csv(metrics).dropna(subset=["val/t_median"])
    # The last validation (step 2) scored the weights that last.ckpt holds.
    ddp = logged.iloc[-1]
    assert int(ddp["step"]) == 1  # Lightning logs validation at the last step's index
    cli = run_cli(["validate", "--config", str(config), "--ckpt_path", str(last)])
    single = {k: float(v) for k, v in cli.trainer.callback_metrics.items()}
    for key in ("val/t_mean", "val/t_median", "val/r_mean", "val/r_median"):
        assert ddp[key] == pytest.approx(single[key], rel=1e-6), key


def _cli_config(root: Path, out: Path) -> Path:
    config = {
        "trainer": {"accelerator": "cpu", "max_steps": 2, "val_check_interval": 1,
                    "check_val_every_n_epoch": None, "num_sanity_val_steps": 0,
                    "enable_progress_bar": False, "default_root_dir": str(out),
                    "log_every_n_steps": 1,
                    "logger": {"class_path": "lightning.pytorch.loggers.CSVLogger",
                               "init_args": {"save_dir": str(out)}}},
        "model": {"model": {"class_path": "robustloc.models.RobustLoc",
                            "init_args": {"backbone": "resnet18", "heads": 2,
                                          "vector_blocks": 1, "decoder_hidden": 32}}},
        "data": {"root": str(root), "scene": "synth_loop",
                 "train_sequences": ["train_a", "train_b"], "test_sequences": ["test_a"],
                 "n_frames": 3, "skip": 1, "image_size": 32, "batch_size": 4,
                 "eval_batch_size": 8, "num_workers": 0},
    }
    out.mkdir(parents=True, exist_ok=True)
    path = out / "config.yaml"
    path.write_text(yaml.safe_dump(config))
    return path
