"""``robustloc-convert``: an authors' checkpoint (random weights in their key layout) becomes a
robustloc checkpoint that computes their forward and that ``robustloc-eval`` (the Hydra app's
eval run) and ``robustloc-stream`` (its checkpoint loader and command) accept."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from PIL import Image

from robustloc.data.layout import image_path, write_sequence_meta
from robustloc.data.poses import write_prepared_poses
from robustloc.inference.checkpoint import load_checkpoint
from robustloc.inference.stream_cli import main as stream_main
from robustloc.training.configs import CONFIG_DIR
from robustloc.training.convert import main as convert_main
from robustloc.training.run import run
from tests.authors_network import authors_forward, authors_layout, random_authors_state
from tests.helpers import stderr_lines

pytestmark = pytest.mark.usefixtures("one_thread")

MEAN, STD = [5736000.0, 620000.0, 110.0], [40.0, 35.0, 1.5]


@pytest.fixture(scope="module")
def theirs(tmp_path_factory) -> tuple[Path, dict, Path]:
    """Their checkpoint file (ResNet18 layout, 3 frames), its state dict, their pose_stats.txt."""
    folder = tmp_path_factory.mktemp("theirs")
    state = {k: v.float() for k, v in random_authors_state(authors_layout("resnet18", 3)).items()}
    criterion = {"sax": torch.tensor([0.25]), "saq": torch.tensor([-2.5]),
                 "srx": torch.tensor([0.5]), "srq": torch.tensor([-3.0])}
    torch.save({"epoch": 41, "model_state_dict": state, "optim_state_dict": {},
                "criterion_state_dict": criterion}, folder / "epoch_41.pth.tar")
    np.savetxt(folder / "pose_stats.txt", np.array([MEAN, STD]))
    return folder / "epoch_41.pth.tar", state, folder / "pose_stats.txt"


@pytest.fixture(scope="module")
def converted(theirs, tmp_path_factory) -> Path:
    source, _, stats = theirs
    out = tmp_path_factory.mktemp("converted") / "model.ckpt"
    assert convert_main(["--from", "reference", str(source), "--out", str(out), "--pose-stats",
                         str(stats), "--n-frames", "3", "--skip", "1"]) == 0
    return out


def test_checkpoint_format(converted, theirs):
    ckpt = torch.load(converted, map_location="cpu", weights_only=True)
    assert ckpt["rotation"] == "logq" and ckpt["epoch"] == 41 and ckpt["global_step"] == 0
    assert ckpt["pose_stats"]["mean"] == MEAN and ckpt["pose_stats"]["std"] == STD
    assert "pytorch-lightning_version" in ckpt
    assert ckpt["converted_from"]["format"] == "reference"
    assert len(ckpt["converted_from"]["ignored"]) == 2 + 6 * 3 * 2 + 2 + 3 * 2  # fc, l2/l1/final, W
    weights = {k: float(ckpt["state_dict"][f"loss.{k}"]) for k in ("alpha", "beta", "gamma", "lam")}
    assert weights == {"alpha": 0.25, "beta": -2.5, "gamma": 0.5, "lam": -3.0}
    config = (converted.parent / "config.yaml").read_text()
    assert "flavor: reference" in config and "backbone: resnet18" in config


def test_stream_loader_rebuilds_the_authors_network(converted, theirs):
    _, state, _ = theirs
    loaded = load_checkpoint(converted)  # the network the converted file records
    assert loaded.model.flavor == "reference" and loaded.data == {"n_frames": 3, "skip": 1,
                                                                 "crop_size": 128}
    np.testing.assert_array_equal(loaded.stats.std, STD)
    x = torch.randn(1, 3, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        ours = loaded.model(x)
        want = authors_forward({k: v.double() for k, v in state.items()}, x.double())
    for level in want:
        torch.testing.assert_close(ours[level].double(), want[level], rtol=1e-4, atol=1e-4)


def test_stream_command_accepts_the_checkpoint(converted, tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(0)
    for i in range(4):
        Image.fromarray(rng.integers(0, 255, (40, 48, 3), dtype=np.uint8)).save(
            frames / f"{1000 + i}.png")
    out = tmp_path / "est.tum"
    assert stream_main(["--checkpoint", str(converted), "--input", str(frames), "--out",
                        str(out), "--image-size", "32", "--crop-size", "32"]) == 0
    assert len(out.read_text().splitlines()) == 4


def write_scene(root: Path) -> None:
    """A tiny prepared synth_loop (its four sequence names), 32 px, UTM-scale line."""
    for k, name in enumerate(["train_a", "train_b", "test_a", "test_b"]):
        seq = root / "synth_loop" / name
        stamps = 1_000_000 + 10**7 * k + 100_000 * np.arange(8)
        poses = np.tile(np.eye(4), (8, 1, 1))
        poses[:, :3, 3] = np.array(MEAN) + np.stack([np.arange(8) * 2.0 + k, np.zeros(8),
                                                     np.zeros(8)], axis=1)
        for i, stamp in enumerate(stamps):
            path = image_path(seq, stamp)
            path.parent.mkdir(parents=True, exist_ok=True)
            Image.fromarray(np.full((32, 32, 3), 20 * i + 10 * k, dtype=np.uint8)).save(path)
        write_prepared_poses(seq / "poses.txt", stamps, poses)
        write_sequence_meta(seq, {"source": "test", "image_size": [32, 32], "camera": None})


def test_eval_app_accepts_the_checkpoint(converted, tmp_path):
    write_scene(tmp_path / "data")
    # The network, its loss and window (3 frames, skip 1) come from the converted file alone;
    # the 128 px crop it records gives way to the smaller image size given here.
    overrides = [f"data_root={tmp_path / 'data'}", "data.image_size=32", "data.batch_size=4",
                 "data.eval_batch_size=8", "data.num_workers=0", "data.persistent_workers=false",
                 "progress_bar=none", "logger=none", f"ckpt_path={converted}"]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, f"run_dir={tmp_path / 'run'}"])
    run(cfg, overrides=overrides, mode="eval")
    results = json.loads((tmp_path / "run" / "results.json").read_text())
    assert results["status"] == "ok", results["error"]
    used = OmegaConf.load(tmp_path / "run" / "config.yaml")
    assert used.model.flavor == "reference" and used.model.backbone == "resnet18"
    assert (used.data.n_frames, used.data.skip, used.data.crop_size) == (3, 1, None)
    assert used.loss.relative_rotation is False
    assert set(results["test"]) >= {"t_mean", "t_median", "r_mean", "r_median"}


def test_command_errors_are_one_line_naming_the_key(theirs, tmp_path, capfd, caplog):
    source, state, _ = theirs
    broken = {k: v for k, v in state.items() if k != "gatt.norm_list.1.bias"}
    torch.save({"model_state_dict": broken}, tmp_path / "broken.pth.tar")
    assert convert_main(["--from", "reference", str(tmp_path / "broken.pth.tar"), "--out",
                         str(tmp_path / "a" / "model.ckpt")]) == 1
    [err] = stderr_lines(capfd, caplog)
    assert "missing key 'gatt.norm_list.1.bias'" in err
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "config.yaml").write_text("mine: 1\n")
    assert convert_main(["--from", "reference", str(source), "--out",
                         str(tmp_path / "b" / "m.ckpt")]) == 1
    assert "config.yaml: exists" in capfd.readouterr().err
    assert (tmp_path / "b" / "config.yaml").read_text() == "mine: 1\n"
    assert convert_main(["--from", "reference", str(tmp_path / "none.pth"), "--out",
                         str(tmp_path / "c" / "m.ckpt")]) == 1
    assert "none.pth: checkpoint not found" in capfd.readouterr().err
