"""Training through the Hydra app and the Lightning CLI: the frame store gives the PNG path's
loss curve, and on-device preprocessing that of the loader when nothing is random."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from hydra import compose, initialize_config_dir
from PIL import Image

from robustloc.data.layout import image_path, write_sequence_meta
from robustloc.data.poses import write_prepared_poses
from robustloc.training.configs import CONFIG_DIR
from robustloc.training.lightning_cli import run_cli
from robustloc.training.run import run

# Two trainings per test, end to end: slow. The windows themselves are checked bit for bit
# against the PNGs in tests/data/test_framestore.py and the on-device preprocessing against the
# loader's in tests/data/test_device_augmentation.py, in the fast suite.
pytestmark = pytest.mark.slow

TINY = ["debug=test", "data.crop_size=28", "trainer.max_steps=2", "trainer.limit_val_batches=0",
        "trainer.num_sanity_val_steps=0", "test=false", "trainer.deterministic=true"]


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    """A tiny ``synth_loop`` of random 32 x 40 frames on a straight UTM-scale track."""
    root = tmp_path_factory.mktemp("store_data")
    rng = np.random.default_rng(0)
    for k, name in enumerate(["train_a", "train_b", "test_a", "test_b"]):
        seq = root / "synth_loop" / name
        stamps = 10**15 + 10**9 * k + 100_000 * np.arange(16, dtype=np.int64)
        poses = np.tile(np.eye(4), (16, 1, 1))
        poses[:, 0, 3] = 5_736_000 + 0.5 * np.arange(16) + k
        poses[:, 1, 3] = 620_000 + 0.2 * np.arange(16)
        for stamp in stamps:
            path = image_path(seq, stamp)
            path.parent.mkdir(parents=True, exist_ok=True)
            Image.fromarray(rng.integers(0, 256, (32, 40, 3), dtype=np.uint8)).save(path)
        write_prepared_poses(seq / "poses.txt", stamps, poses)
        write_sequence_meta(seq, {"source": "test", "image_size": [32, 40], "camera": None})
    return root


def _losses(csv: Path) -> np.ndarray:
    rows = pd.read_csv(csv).dropna(subset=["train/loss"])
    return rows.sort_values("step")["train/loss"].to_numpy()


def _hydra_losses(root: Path, run_dir: Path, *overrides: str) -> np.ndarray:
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=[f"data_root={root}", *TINY, *overrides,
                                           f"run_dir={run_dir}"])
    run(cfg)
    return _losses(run_dir / "csv" / "metrics.csv")


def test_hydra_app_same_loss_curve_with_the_store(root, tmp_path):
    stored = _hydra_losses(root, tmp_path / "store", "data.frame_store=true")
    decoded = _hydra_losses(root, tmp_path / "png", "data.frame_store=false")
    assert len(stored) == 2 and np.array_equal(stored, decoded)
    # on the device without randomness: the loader's preprocessing to float rounding
    device = _hydra_losses(root, tmp_path / "dev", "augmentation=none", "data.augment_on=device")
    loader = _hydra_losses(root, tmp_path / "ldr", "augmentation=none", "data.augment_on=loader")
    np.testing.assert_allclose(device, loader, rtol=1e-4)


def _cli_losses(root: Path, out: Path, frame_store: bool) -> np.ndarray:
    config = {
        "seed_everything": 0,
        "trainer": {"accelerator": "cpu", "max_steps": 2, "limit_val_batches": 0,
                    "num_sanity_val_steps": 0, "enable_progress_bar": False,
                    "log_every_n_steps": 1, "deterministic": True,
                    "default_root_dir": str(out),
                    "logger": {"class_path": "lightning.pytorch.loggers.CSVLogger",
                               "init_args": {"save_dir": str(out)}}},
        "model": {"model": {"class_path": "robustloc.models.RobustLoc",
                            "init_args": {"backbone": "resnet18", "heads": 2,
                                          "vector_blocks": 1, "decoder_hidden": 32}}},
        "data": {"root": str(root), "scene": "synth_loop",
                 "train_sequences": ["train_a", "train_b"], "test_sequences": ["test_a"],
                 "n_frames": 3, "skip": 1, "image_size": 32, "crop_size": 28, "batch_size": 4,
                 "num_workers": 0, "frame_store": frame_store},
    }
    out.mkdir(parents=True)
    (out / "config.yaml").write_text(yaml.safe_dump(config))
    run_cli(["fit", "--config", str(out / "config.yaml")])
    [csv] = out.rglob("metrics.csv")
    return _losses(csv)


def test_lightning_cli_same_loss_curve_with_the_store(root, tmp_path):
    stored = _cli_losses(root, tmp_path / "store", True)
    decoded = _cli_losses(root, tmp_path / "png", False)
    assert len(stored) == 2 and np.array_equal(stored, decoded)
