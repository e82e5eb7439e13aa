"""Lightning CLI: ``robustloc fit|predict --config``, ``--help``, the network's rotation,
checkpoints that rebuild the network alone."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from evo.tools.file_interface import read_tum_trajectory_file
from scipy.spatial.transform import Rotation

from robustloc.data.datamodule import PoseDataModule
from robustloc.data.layout import read_sequence
from robustloc.inference.checkpoint import CONFIG_KEY
from robustloc.models import RobustLoc
from robustloc.training.checkpoint_io import AtomicCheckpointIO
from robustloc.training.lightning_cli import RobustLocCLI, main, run_cli
from robustloc.training.module import RobustLocModule


def _config(root: Path, out: Path, rotation: str = "logq") -> Path:
    config = {
        "trainer": {"accelerator": "cpu", "max_steps": 1, "limit_val_batches": 1,
                    "num_sanity_val_steps": 0, "enable_progress_bar": False,
                    "default_root_dir": str(out),
                    "logger": {"class_path": "lightning.pytorch.loggers.CSVLogger",
                               "init_args": {"save_dir": str(out)}}},
        "model": {"model": {"class_path": "robustloc.models.RobustLoc",
                            "init_args": {"backbone": "resnet18", "heads": 2,
                                          "vector_blocks": 1, "decoder_hidden": 32,
                                          "rotation": rotation}}},
        "data": {"root": str(root), "scene": "synth_loop",
                 "train_sequences": ["train_a", "train_b"], "test_sequences": ["test_a"],
                 "n_frames": 3, "skip": 1, "image_size": 32, "batch_size": 4,
                 "eval_batch_size": 8, "num_workers": 0},
    }
    path = out / "config.yaml"
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(config))
    return path


def test_fit_one_batch_then_predict_from_a_yaml_config(tiny_root, tmp_path, capsys):
    config = _config(tiny_root, tmp_path / "run")
    assert main(["fit", "--config", str(config)]) == 0
    [last] = (tmp_path / "run").rglob("last.ckpt")
    assert f"  {last}\n" in capsys.readouterr().out  # it names the checkpoints it wrote
    saved = torch.load(last, map_location="cpu", weights_only=True)
    assert saved["global_step"] == 1
    assert saved["optimizer_states"][0]["param_groups"][0]["lr"] == 2e-4
    assert saved["optimizer_states"][0]["param_groups"][0]["weight_decay"] == 5e-4
    cli = run_cli(["predict", "--config", str(config), "--ckpt_path", str(last)])
    [tum] = Path(cli.trainer.log_dir).glob("predictions/test_a.pred.tum")
    printed = capsys.readouterr().out
    assert f"robustloc predict: wrote\n  {tum}\n" in printed  # every file it wrote, named
    predicted = read_tum_trajectory_file(str(tum))
    truth = read_sequence(tiny_root / "synth_loop" / "test_a")
    # TUM stamps in seconds: the prepared microseconds / 1e6, exactly.
    np.testing.assert_array_equal(predicted.timestamps, truth.timestamps / 1e6)
    # The written poses are the centre frames' predictions of the checkpoint's network, computed
    # here by a plain window-by-window forward, un-normalised in float64 with numpy and decoded
    # (log q = half the rotation vector) by scipy.
    model = RobustLoc(backbone="resnet18", heads=2, vector_blocks=1, decoder_hidden=32)
    model.load_state_dict({k[len("model."):]: v for k, v in saved["state_dict"].items()
                           if k.startswith("model.")})
    model.eval()
    mean = np.asarray(saved["pose_stats"]["mean"], dtype=np.float64)
    std = np.asarray(saved["pose_stats"]["std"], dtype=np.float64)
    raw, frames = [], []
    with torch.no_grad():
        for batch in cli.datamodule.predict_dataloader():
            raw.append(model(batch["images"])["L"][:, 3 // 2].double().numpy())
            frames.append(batch["frames"][:, 3 // 2].numpy())
    raw = np.concatenate(raw)[np.argsort(np.concatenate(frames), kind="stable")]
    assert len(raw) == len(truth.timestamps)
    np.testing.assert_allclose(predicted.positions_xyz, raw[:, :3] * std + mean, rtol=0,
                               atol=1e-6)
    q_xyzw = Rotation.from_rotvec(2.0 * raw[:, 3:]).as_quat()
    q_wxyz = np.roll(q_xyzw, 1, axis=1) * np.where(q_xyzw[:, 3:] < 0, -1.0, 1.0)
    np.testing.assert_allclose(predicted.orientations_quat_wxyz, q_wxyz, rtol=0, atol=1e-9)

    # The checkpoint alone rebuilds the network and its window: a config without them (and the
    # checkpoint copied into another folder) predicts the same; the command line still wins.
    recorded = saved[CONFIG_KEY]
    assert recorded["model"]["_target_"] == "robustloc.models.RobustLoc"
    assert recorded["model"]["heads"] == 2 and recorded["data"]["image_size"] == 32
    bare = yaml.safe_load(config.read_text())
    del bare["model"]
    for key in ("n_frames", "skip", "image_size"):
        del bare["data"][key]
    bare["trainer"]["logger"]["init_args"]["save_dir"] = str(tmp_path / "alone")
    alone = tmp_path / "alone" / "model.ckpt"
    alone.parent.mkdir()
    shutil.copy(last, alone)
    (tmp_path / "alone" / "bare.yaml").write_text(yaml.safe_dump(bare))
    again = run_cli(["predict", "--config", str(tmp_path / "alone" / "bare.yaml"),
                     "--ckpt_path", str(alone)])
    assert again.model.network_config == recorded
    [tum_alone] = Path(again.trainer.log_dir).glob("predictions/test_a.pred.tum")
    assert tum_alone.read_text() == tum.read_text()
    overridden = run_cli(["predict", "--config", str(tmp_path / "alone" / "bare.yaml"),
                          "--ckpt_path", str(alone), "--data.n_frames", "1"])
    assert overridden.datamodule.n_frames == 1


def test_the_rotation_is_the_network_s_alone(tiny_root, tmp_path):
    cli_args = ["--config", str(_config(tiny_root, tmp_path, rotation="quat"))]
    cli = RobustLocCLI(RobustLocModule, PoseDataModule, args=cli_args, run=False,
                       auto_configure_optimizers=False)
    assert cli.model.model.rotation.name == "quat" and not hasattr(cli.datamodule, "rotation")
    with pytest.raises(SystemExit):
        RobustLocCLI(RobustLocModule, PoseDataModule, args=[*cli_args, "--data.rotation", "quat"],
                     run=False, auto_configure_optimizers=False)


def test_the_cli_trainer_writes_checkpoints_atomically(tiny_root, tmp_path):
    cli = RobustLocCLI(RobustLocModule, PoseDataModule, run=False, auto_configure_optimizers=False,
                       args=["--config", str(_config(tiny_root, tmp_path))])
    assert type(cli.trainer.strategy.checkpoint_io) is AtomicCheckpointIO


def test_help_lists_every_option(capsys):
    with pytest.raises(SystemExit) as done:
        main(["fit", "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    for option in ("--config", "--trainer.max_epochs", "--trainer.deterministic",
                   "--model.model", "--model.loss", "--model.optimizer", "--model.scheduler",
                   "--data.n_frames", "--data.augmentation",
                   "--checkpoint.monitor", "--last_checkpoint.every_n_train_steps",
                   "--last_on_exception.dirpath", "--ckpt_path"):
        assert option in text, option
    for sub in ("fit", "validate", "test", "predict"):
        with pytest.raises(SystemExit) as done:
            main([sub, "--help"])
        assert done.value.code == 0


def test_console_script_exits_0_after_a_run_and_non_zero_on_a_bad_argument(tiny_root, tmp_path):
    """The console script's entry point: status 0 (an int, not the CLI object) after a fit, 2
    for a bad argument."""
    from robustloc.training.cli import main as console

    config = _config(tiny_root, tmp_path / "run")
    assert console(["fit", "--config", str(config)]) == 0
    with pytest.raises(SystemExit) as bad:
        console(["fit", "--config", str(config), "--trainer.max_epochs", "many"])
    assert bad.value.code == 2


def test_the_resume_command_repeats_the_run_s_own_arguments():
    from robustloc.training.lightning_cli import _resume_command

    argv = ["--config", "my run.yaml", "--ckpt_path", "old.ckpt", "--trainer.max_steps=3",
            "--ckpt_path=older.ckpt"]
    assert _resume_command(argv, Path("runs/last.ckpt")) == (
        "robustloc fit --config 'my run.yaml' --trainer.max_steps=3 --ckpt_path runs/last.ckpt")


def test_data_settings_other_than_the_fit_s_are_named(tiny_root, tmp_path):
    from robustloc.training.lightning_cli import fit_data_differences

    log_dir = tmp_path / "lightning_logs" / "version_0"
    (log_dir / "checkpoints").mkdir(parents=True)
    config = yaml.safe_load(_config(tiny_root, tmp_path / "fit").read_text())
    (log_dir / "config.yaml").write_text(yaml.safe_dump(config))  # as robustloc fit saves it
    ckpt = log_dir / "checkpoints" / "last.ckpt"
    same = PoseDataModule(**config["data"])
    assert fit_data_differences(ckpt, same) == []
    other = PoseDataModule(**{**config["data"], "n_frames": 5, "image_size": 128})
    assert fit_data_differences(ckpt, other) == ["data.n_frames: 5 here, 3 in the fit",
                                                 "data.image_size: 128 here, 32 in the fit"]
    assert fit_data_differences(tmp_path / "elsewhere" / "x.ckpt", other) == []


def test_an_unprepared_synthetic_scene_names_the_command_that_renders_it(tmp_path, capsys):
    config = _config(tmp_path / "data", tmp_path / "run")
    assert main(["fit", "--config", str(config)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"robustloc fit: error: {tmp_path / 'data' / 'synth_loop'}: prepared scene "
                       "not found; render it with: robustloc-prepare synthetic --scene synth_loop "
                       f"--root {tmp_path / 'data'}")
    assert "Traceback" not in "\n".join(err)


def test_the_front_hands_a_subcommand_or_a_config_file_to_lightning(monkeypatch, capsys):
    import robustloc.training.lightning_cli as lightning_cli
    from robustloc.training import cli

    handed = []
    monkeypatch.setattr(lightning_cli, "main", lambda argv: handed.append(argv) or 0)
    for argv in (["fit", "--trainer.max_steps=1"], ["--config", "run.yaml"], ["-c=run.yaml"],
                 ["--print_config"]):
        assert cli.main(argv) == 0
    assert handed == [["fit", "--trainer.max_steps=1"], ["--config", "run.yaml"],
                      ["-c=run.yaml"], ["--print_config"]]
    with pytest.raises(SystemExit) as helped:
        cli.main(["--help"])
    helped_out = capsys.readouterr().out
    assert helped.value.code == 0 and all(name in helped_out for name in cli.SUBCOMMANDS)
    with pytest.raises(SystemExit) as bare:
        cli.main([])
    assert bare.value.code == 2 and len(handed) == 4
    assert set(cli.SUBCOMMANDS) == set(RobustLocCLI.subcommands())
