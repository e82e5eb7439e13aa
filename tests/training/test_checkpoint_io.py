"""The atomic checkpoint writer is a plugin of every trainer config, not a callback's side
effect."""

from __future__ import annotations

import pytest
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from robustloc.training.checkpoint_io import AtomicCheckpointIO
from robustloc.training.configs import CONFIG_DIR


@pytest.mark.parametrize("trainer", ["default", "cpu", "gpu", "ddp"])
def test_the_trainer_built_from_each_trainer_config_writes_atomically(trainer, tmp_path):
    overrides = [f"trainer={trainer}", f"run_dir={tmp_path}"]
    if trainer in ("gpu", "ddp"):
        # On the CPU: their accelerator and device count set aside, all else as written.
        overrides += ["trainer.accelerator=cpu", "trainer.devices=1"]
    if trainer == "ddp":
        overrides.append("trainer.sync_batchnorm=false")
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    built = instantiate(cfg.trainer, logger=False, enable_checkpointing=False)
    assert type(built.strategy.checkpoint_io) is AtomicCheckpointIO
