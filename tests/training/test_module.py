"""RobustLocModule: centre-frame scoring in float64, TUM outputs checked with evo, optimiser,
NaN / Ctrl-C safety, predict; the trajectory plot and the mean-pose baseline."""

from __future__ import annotations

import signal
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import pandas as pd
import pytest
import torch
from evo.core import metrics as evo_metrics
from evo.tools.file_interface import read_tum_trajectory_file
from lightning.pytorch.callbacks import Callback
from lightning.pytorch.loggers import CSVLogger
from PIL import Image
from scipy.spatial.transform import Rotation

from robustloc.data.datamodule import PoseDataModule
from robustloc.data.layout import read_sequence
from robustloc.metrics import recall_key
from robustloc.models import RobustLoc
from robustloc.training.callbacks import LastCheckpointOnException
from robustloc.training.loggers import ContinuingCSVLogger
from robustloc.training.mean_pose import mean_pose, mean_pose_errors
from robustloc.training.module import NonFiniteLossError, RobustLocModule
from robustloc.trajectory import ERRORS_COLUMNS, plot_trajectories


def _data(root: Path) -> PoseDataModule:
    return PoseDataModule(str(root), "synth_loop", ["train_a", "train_b"], ["test_a", "test_b"],
                          n_frames=3, skip=1, image_size=32, batch_size=4, num_workers=0,
                          augmentation="none")


def _module(rotation: str = "logq", **kwargs) -> RobustLocModule:
    torch.manual_seed(0)
    model = RobustLoc(backbone="resnet18", rotation=rotation, heads=2, vector_blocks=1,
                      decoder_hidden=32)
    return RobustLocModule(model, **kwargs)


def _trainer(tmp_path: Path, **kwargs) -> pl.Trainer:
    options = dict(accelerator="cpu", logger=False, enable_progress_bar=False,
                   enable_model_summary=False, enable_checkpointing=False,
                   default_root_dir=str(tmp_path), num_sanity_val_steps=0)
    return pl.Trainer(**{**options, **kwargs})


def _evo_errors(gt, est, relation) -> np.ndarray:
    ape = evo_metrics.APE(relation)
    ape.process_data((gt, est))
    return ape.error


def test_test_outputs_are_tum_files_that_evo_scores_like_the_module(tiny_root, tmp_path):
    out = tmp_path / "traj"
    thresholds = [(0.5, 5.0), (2.0, 30.0), (10.0, 90.0)]
    module = _module(trajectory_dir=str(out), thresholds=thresholds)
    logged = _trainer(tmp_path).test(module, datamodule=_data(tiny_root))[0]
    t_err, r_err = [], []
    for name in ("test_a", "test_b"):
        truth = read_sequence(tiny_root / "synth_loop" / name)
        gt = read_tum_trajectory_file(str(out / f"{name}.gt.tum"))
        est = read_tum_trajectory_file(str(out / f"{name}.pred.tum"))
        # Every test frame is scored once, in order, at full float64 precision; TUM time stamps
        # are seconds (the prepared microseconds, written exactly).
        np.testing.assert_array_equal(gt.timestamps, truth.timestamps / 1e6)
        np.testing.assert_array_equal(est.timestamps, gt.timestamps)
        np.testing.assert_allclose(gt.positions_xyz, truth.poses[:, :3, 3], rtol=0, atol=1e-9)
        q_xyzw = Rotation.from_matrix(truth.poses[:, :3, :3]).as_quat()
        dots = np.abs(np.sum(gt.orientations_quat_wxyz * np.roll(q_xyzw, 1, axis=1), axis=1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-9)
        t_err.append(_evo_errors(gt, est, evo_metrics.PoseRelation.translation_part))
        r_err.append(_evo_errors(gt, est, evo_metrics.PoseRelation.rotation_angle_deg))
        assert logged[f"test/{name}/t_mean"] == pytest.approx(t_err[-1].mean(), rel=1e-6)
        # <sequence>.errors.csv: the same frames, the errors evo finds and PoseErrors scores.
        table = np.genfromtxt(out / f"{name}.errors.csv", delimiter=",", names=True)
        assert table.dtype.names == ERRORS_COLUMNS
        np.testing.assert_array_equal(table["timestamp"], gt.timestamps)
        np.testing.assert_allclose(table["t_err_m"], t_err[-1], rtol=0, atol=1e-6)
        np.testing.assert_allclose(table["r_err_deg"], r_err[-1], rtol=0, atol=1e-4)
        for key in ("t_mean", "t_median", "r_mean", "r_median"):
            column = table["t_err_m" if key[0] == "t" else "r_err_deg"]
            value = column.mean() if key.endswith("mean") else np.median(column)
            assert logged[f"test/{name}/{key}"] == pytest.approx(value, rel=1e-9, abs=1e-12)
        pred = np.stack([table[c] for c in ERRORS_COLUMNS[3:10]], axis=1)
        np.testing.assert_allclose(pred[:, :3], est.positions_xyz, rtol=0, atol=1e-9)
        np.testing.assert_allclose(pred[:, 3:], est.orientations_quat_wxyz, rtol=0, atol=1e-12)
        true = np.stack([table[c] for c in ERRORS_COLUMNS[10:]], axis=1)
        np.testing.assert_allclose(true[:, :3], truth.poses[:, :3, 3], rtol=0, atol=1e-9)
    t_err, r_err = np.concatenate(t_err), np.concatenate(r_err)
    assert logged["test/t_mean"] == pytest.approx(t_err.mean(), rel=1e-6)
    assert logged["test/t_median"] == pytest.approx(np.median(t_err), rel=1e-6)
    assert logged["test/r_mean"] == pytest.approx(r_err.mean(), rel=1e-5)
    assert logged["test/r_median"] == pytest.approx(np.median(r_err), rel=1e-5)
    for metres, degrees in thresholds:
        share = np.mean((t_err < metres) & (r_err < degrees))
        assert logged[f"test/{recall_key(metres, degrees)}"] == pytest.approx(share, abs=1e-12)
    assert (out / "trajectories.png").is_file()


def test_predict_unnormalises_in_float64(tiny_root, tmp_path):
    data = _data(tiny_root)
    module = _module(rotation="quat")
    predictions = _trainer(tmp_path, limit_predict_batches=1).predict(module, datamodule=data)
    batch = next(iter(data.predict_dataloader()))
    module.eval()
    with torch.no_grad():
        raw = module.model(batch["images"])["L"].double().numpy()
    expected = raw[..., :3] * data.stats.std + data.stats.mean  # numpy float64 reference
    got = predictions[0]["t"].numpy()
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
    as_float32 = data.stats.denormalize(torch.from_numpy(raw[..., :3]).float()).double().numpy()
    assert np.abs(as_float32 - expected).max() > 1e-3  # why float64 matters at UTM scale
    q = raw[..., 3:] / np.linalg.norm(raw[..., 3:], axis=-1, keepdims=True)
    q *= np.sign(q[..., :1])
    np.testing.assert_allclose(predictions[0]["q"].numpy(), q, atol=1e-9)
    poses = predictions[0]["poses"].numpy()
    np.testing.assert_allclose(poses[..., :3, 3], expected, atol=1e-6)
    np.testing.assert_allclose(poses[..., :3, :3], Rotation.from_quat(
        np.roll(q.reshape(-1, 4), -1, axis=1)).as_matrix().reshape(poses[..., :3, :3].shape),
        atol=1e-9)
    assert torch.equal(predictions[0]["timestamps"], batch["timestamps"])


def test_optimiser_is_the_papers_adam_over_network_and_loss_weights():
    module = _module()
    optimizer = module.configure_optimizers()
    assert isinstance(optimizer, torch.optim.Adam)
    assert all(g["lr"] == 2e-4 and g["weight_decay"] == 5e-4 for g in optimizer.param_groups)
    optimised = {id(p) for g in optimizer.param_groups for p in g["params"]}
    for name in ("alpha", "beta", "gamma", "lam"):
        assert id(getattr(module.loss, name)) in optimised
    assert {id(p) for p in module.model.parameters()} <= optimised
    scheduled = _module(scheduler=lambda opt: torch.optim.lr_scheduler.StepLR(opt, 5),
                        scheduler_interval="step").configure_optimizers()
    assert scheduled["lr_scheduler"]["interval"] == "step"
    assert isinstance(scheduled["lr_scheduler"]["scheduler"], torch.optim.lr_scheduler.StepLR)


@pytest.mark.parametrize("rotation", ["logq", "quat"])
def test_rotation_targets_are_the_poses_encoded_by_the_network(tiny_root, rotation):
    data = _data(tiny_root)
    data.setup("fit")
    batch = next(iter(data.train_dataloader()))
    module = _module(rotation=rotation)
    outputs = module.model(batch["images"])
    got, _ = module._loss(outputs, batch)
    # The same rotations encoded independently by scipy: log q = half the rotation vector;
    # the unit quaternion (w, x, y, z) on the w >= 0 hemisphere.
    matrices = Rotation.from_matrix(batch["poses"][..., :3, :3].reshape(-1, 3, 3).numpy())
    if rotation == "logq":
        encoded = matrices.as_rotvec() / 2
    else:
        xyzw = matrices.as_quat()
        encoded = np.roll(xyzw, 1, axis=1) * np.where(xyzw[:, 3:] < 0, -1.0, 1.0)
    r = torch.from_numpy(encoded).float().reshape(*batch["t"].shape[:2], -1)
    want, _ = module.loss(outputs, batch["t"], r)
    torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-6)
    assert "r" not in batch and not hasattr(data, "rotation")


class _Sabotage(Callback):
    """From step ``at`` on, corrupt the batch (NaN images) or raise Ctrl-C."""

    def __init__(self, at: int, what: str) -> None:
        self.at, self.what = at, what

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if trainer.global_step >= self.at:
            if self.what == "ctrl-c":
                raise KeyboardInterrupt
            batch["images"].fill_(float("nan"))


def test_nan_loss_stops_with_a_clear_error_and_a_usable_last_ckpt(tiny_root, tmp_path):
    ckpts = tmp_path / "checkpoints"
    trainer = _trainer(tmp_path, max_steps=10, limit_val_batches=0, log_every_n_steps=1,
                       logger=CSVLogger(str(tmp_path), name="csv", version=""),
                       callbacks=[_Sabotage(2, "nan"), LastCheckpointOnException(ckpts)])
    with pytest.raises(NonFiniteLossError, match="non-finite training loss.*step 2"):
        trainer.fit(_module(), datamodule=_data(tiny_root))
    saved = torch.load(ckpts / "last.ckpt", map_location="cpu", weights_only=True)
    assert saved["global_step"] == 2
    assert all(torch.isfinite(v).all() for v in saved["state_dict"].values()
               if v.is_floating_point())
    assert saved["pose_stats"]["mean"][0] == pytest.approx(5_736_000, abs=50)
    logged = pd.read_csv(tmp_path / "csv" / "metrics.csv")
    for column in ("train/loss", "train/alpha", "train/beta", "train/gamma", "train/lam"):
        assert logged[column].notna().sum() == 2
    resumed = _trainer(tmp_path, max_steps=3, limit_val_batches=0)
    resumed.fit(_module(), datamodule=_data(tiny_root), ckpt_path=str(ckpts / "last.ckpt"))
    assert resumed.global_step == 3


def test_ctrl_c_saves_last_ckpt(tiny_root, tmp_path):
    ckpts = tmp_path / "checkpoints"
    trainer = _trainer(tmp_path, max_steps=10, limit_val_batches=0,
                       callbacks=[_Sabotage(1, "ctrl-c"), LastCheckpointOnException(ckpts)])
    try:
        with pytest.raises(SystemExit):  # Lightning turns Ctrl-C into a graceful exit(1)
            trainer.fit(_module(), datamodule=_data(tiny_root))
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)  # Lightning ignores SIGINT after
    assert torch.load(ckpts / "last.ckpt", map_location="cpu",
                      weights_only=True)["global_step"] == 1


def test_checkpoint_carries_the_stats_for_prediction_without_data(tiny_root, tmp_path):
    data = _data(tiny_root)
    trainer = _trainer(tmp_path, max_steps=1, limit_val_batches=0)
    trainer.fit(_module(), datamodule=data)
    trainer.save_checkpoint(tmp_path / "m.ckpt")
    fresh = _module()
    fresh.on_load_checkpoint(torch.load(tmp_path / "m.ckpt", weights_only=True))
    np.testing.assert_array_equal(fresh.stats.mean, data.stats.mean)
    batch = next(iter(data.predict_dataloader()))
    assert fresh.predict_step(batch, 0)["t"].shape == (*batch["t"].shape[:2], 3)
    np.testing.assert_array_equal(fresh.stats.std, data.stats.std)
    assert fresh.stats.source == data.stats.source
    assert fresh.stats.source.startswith("scene=synth_loop train=train_a,train_b ")
    # predict_step un-normalises with them: model output * std + mean (numpy, float64).
    fresh.eval()
    with torch.no_grad():
        got = fresh.predict_step(batch, 0)["t"].numpy()
        raw = fresh.model(batch["images"])["L"].double().numpy()
    np.testing.assert_allclose(got, raw[..., :3] * np.asarray(data.stats.std)
                               + np.asarray(data.stats.mean), rtol=0, atol=1e-6)


def test_trajectory_plot_draws_truth_blue_and_estimate_red(tmp_path):
    s = np.linspace(0, 2 * np.pi, 50)
    gt = np.stack([5_736_000 + 30 * np.cos(s), 620_000 + 30 * np.sin(s), np.zeros_like(s)], 1)
    png = plot_trajectories({"a": (gt, gt + 3.0), "b": (gt, gt - 2.0)}, tmp_path / "p.png")
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert rgb.shape[1] > rgb.shape[0]  # one panel per sequence, side by side
    blue = (rgb[..., 2] > 200) & (rgb[..., 0] < 60) & (rgb[..., 1] < 60)
    red = (rgb[..., 0] > 200) & (rgb[..., 1] < 60) & (rgb[..., 2] < 60)
    assert blue.sum() > 2 * red.sum() > 0  # the truth is drawn bolder than the estimate


def test_mean_pose_baseline_closed_form():
    def pose(x, yaw_deg):
        p = np.eye(4)
        p[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
        p[0, 3] = x
        return p

    train = [np.stack([pose(0.0, -30.0), pose(10.0, 30.0)])]
    t, q = mean_pose(train)
    np.testing.assert_allclose(t, [5.0, 0.0, 0.0])
    np.testing.assert_allclose(q, [1.0, 0.0, 0.0, 0.0], atol=1e-12)
    errors = mean_pose_errors(train, np.stack([pose(5.0, 0.0), pose(8.0, 90.0)]))
    assert errors["t_mean"] == pytest.approx(1.5) and errors["t_median"] == pytest.approx(1.5)
    assert errors["r_mean"] == pytest.approx(45.0) and errors["r_median"] == pytest.approx(45.0)
    # Two training sequences of unequal length: every frame weighs the same. Frames at x = 0,
    # 10, 20 average to x = 10 (12.5 if each sequence weighed the same). Rotations about z by
    # -30, 30, 90 degrees: q q^T summed over (cos a/2, sin a/2) in the (w, z) plane is
    # n/2 I + 1/2 [[C, S], [S, -C]] with C = sum cos a = sqrt(3), S = sum sin a = 1, whose top
    # eigenvector is the rotation by atan2(S, C) = 30 degrees (49.1 per sequence).
    train = [np.stack([pose(0.0, -30.0), pose(10.0, 30.0)]), np.stack([pose(20.0, 90.0)])]
    t, q = mean_pose(train)
    np.testing.assert_allclose(t, [10.0, 0.0, 0.0], atol=1e-12)
    half = np.radians(15.0)
    np.testing.assert_allclose(q, [np.cos(half), 0.0, 0.0, np.sin(half)], atol=1e-12)
    # Three test poses, so that median and mean differ: errors 0, 3, 12 m and 0, 30, 90 deg.
    errors = mean_pose_errors(train, np.stack([pose(10.0, 30.0), pose(13.0, 60.0),
                                               pose(22.0, 120.0)]))
    assert errors["t_mean"] == pytest.approx(5.0) and errors["t_median"] == pytest.approx(3.0)
    assert errors["r_mean"] == pytest.approx(40.0) and errors["r_median"] == pytest.approx(30.0)


def test_shared_trunk_evaluation_scores_like_the_plain_forward(tiny_root, tmp_path):
    scores, modules = [], []
    for shared in (True, False):
        modules.append(_module(shared_trunk=shared, trajectory_dir=str(tmp_path / str(shared))))
        scores.append(_trainer(tmp_path).test(modules[-1], datamodule=_data(tiny_root))[0])
    assert scores[0] == pytest.approx(scores[1], rel=1e-5)
    assert modules[1].shared is None
    # Each of the 2 x 24 test frames went through the trunk once, not once per window (3x).
    assert modules[0].shared.trunk_frames == 48


def resumable_fit(root: Path, folder: Path, ckpt_path: str | None = None, callbacks=(),
                  limit_train_batches: int | None = None) -> dict:
    """Six deterministic steps of a tiny RobustLoc on ``root``'s synth_loop, logging every
    step's loss to ``<folder>/csv/metrics.csv`` (continued on resume); returns the weights."""
    data = PoseDataModule(str(root), "synth_loop", ["train_a", "train_b"],
                          ["test_a", "test_b"], n_frames=3, skip=1, image_size=32,
                          batch_size=4, num_workers=0, augmentation="more")
    logger = ContinuingCSVLogger(str(folder), name="csv", version="",
                                 flush_logs_every_n_steps=1)
    trainer = _trainer(folder, max_steps=6, limit_val_batches=0, deterministic=True,
                       log_every_n_steps=1, logger=logger, callbacks=list(callbacks),
                       limit_train_batches=limit_train_batches)
    module = _module()
    trainer.fit(module, datamodule=data, ckpt_path=ckpt_path)
    return module.state_dict()


def logged_losses(folder: Path) -> pd.Series:
    """``train/loss`` by step from what :func:`resumable_fit` logged in ``folder``."""
    logged = pd.read_csv(folder / "csv" / "metrics.csv").dropna(subset=["train/loss"])
    return logged.set_index("step")["train/loss"]


def test_resume_after_ctrl_c_mid_step_gives_the_uninterrupted_weights(tiny_root, tmp_path):
    def fit(folder, ckpt_path=None, callbacks=()):
        return resumable_fit(tiny_root, folder, ckpt_path, callbacks)

    losses = logged_losses

    whole = fit(tmp_path / "a")
    ckpts = tmp_path / "b" / "checkpoints"
    try:
        with pytest.raises(SystemExit):  # Ctrl-C in step 3, after its batch was loaded
            fit(tmp_path / "b", callbacks=[_Sabotage(3, "ctrl-c"),
                                           LastCheckpointOnException(ckpts)])
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    resumed = fit(tmp_path / "b", str(ckpts / "last.ckpt"))
    assert whole.keys() == resumed.keys()
    for key, value in whole.items():
        assert torch.equal(value, resumed[key]), key
    # The logged steps carry on where they stopped (not one ahead), with the same losses.
    assert losses(tmp_path / "b").index.tolist() == list(range(6))
    assert losses(tmp_path / "b").tolist() == losses(tmp_path / "a").tolist()
