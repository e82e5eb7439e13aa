"""LightningModule: a pose network + its loss + pose-error metrics + the optimiser.

Thin by design: the network (``robustloc.models``) and the loss (``robustloc.losses``) are pure
``nn.Module``s passed in; this module only wires them to Lightning. Batches are the dicts of
``robustloc.data.datamodule.PoseDataModule`` (``images`` (B, N, 3, H, W), ``t`` (B, N, 3)
normalised translation, ``poses`` (B, N, 4, 4) float64 camera-to-world, ``sequence`` (B,),
``frames`` / ``timestamps`` (B, N)). The rotation targets are encoded here from ``poses`` by the
network's own representation (``model.rotation``), which no other object holds.

Validation and test score the centre frame ``N // 2`` of every window (each frame of a split is
the centre of exactly one window). Predicted translations are un-normalised in float64 with the
training split's :class:`~robustloc.data.poses.PoseStats` (float32 loses about half a metre at
UTM scale) and rotations are decoded to unit quaternions (w, x, y, z).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from lightning.pytorch.loggers import TensorBoardLogger, WandbLogger
from lightning.pytorch.utilities import rank_zero_warn
from PIL import Image
from torch import nn

from robustloc.curves import Curve, write_error_curves
from robustloc.data.dataset import sequence_seconds
from robustloc.data.poses import PoseStats
from robustloc.geometry import matrix_to_quaternion, quaternion_to_matrix
from robustloc.inference import SharedTrunk, decode_poses
from robustloc.inference.checkpoint import CONFIG_KEY, DATA_KEYS
from robustloc.losses import RobustLocLoss
from robustloc.metrics import AUC_BOUNDS, OUTDOOR_THRESHOLDS, PoseErrors, with_every_family
from robustloc.models.backbone import MIN_IMAGE_SIZE
from robustloc.models.trunk_head import has_split
from robustloc.trajectory import plot_trajectories, rows_by_sequence, write_trajectories

__all__ = ["NonFiniteLossError", "RobustLocModule", "default_optimizer"]


class NonFiniteLossError(FloatingPointError):
    """Training produced a NaN/inf loss or gradient; the weights were left untouched."""


def default_optimizer() -> OptimizerCallable:
    """The paper's optimiser: Adam, learning rate 2e-4, weight decay 5e-4."""
    return functools.partial(torch.optim.Adam, lr=2e-4, weight_decay=5e-4)


class RobustLocModule(pl.LightningModule):
    """Train / validate / test / predict a pose network.

    Args:
        model: the network: ``forward(images (B, N, 3, H, W)) -> {level: (B, N, 3 + d)}`` with
            attributes ``output_level`` (key of the final prediction) and ``rotation`` (a
            :class:`~robustloc.geometry.RotationRepresentation`).
        loss: ``loss(outputs, t (B, N, 3), r (B, N, d)) -> (total, components)`` with ``r`` the
            rotations of ``poses`` encoded by ``model.rotation``; its learnable
            weights (e.g. ``alpha``, ``beta``, ``gamma``, ``lam``) are optimised with the network
            and logged as components (``train/<name>``).
            Default :class:`~robustloc.losses.RobustLocLoss`.
        optimizer: ``params -> Optimizer`` (a ``functools.partial`` / Hydra ``_partial_``);
            default Adam(lr=2e-4, weight_decay=5e-4) as in the paper.
        scheduler: optional ``optimizer -> LRScheduler``.
        scheduler_interval: ``"epoch"`` or ``"step"``.
        monitor: metric a plateau scheduler watches (the checkpoint callback watches it too).
        trajectory_dir: where ``test`` writes the TUM trajectories, the plot and the
            cumulative error curves (``cumulative_errors.png`` / ``.csv``, a line per
            sequence); default ``<trainer.log_dir>/trajectories``.
        figures: draw the trajectory plot (also logged as an image) and the cumulative error
            curves at test time (false: the TUM trajectories and the per-frame errors only;
            the figures of an earlier test in the same folder are removed).
        shared_trunk: in validation, test and predict, run each frame through the network's
            per-frame trunk once although it appears in up to N windows
            (:class:`~robustloc.inference.SharedTrunk`; same outputs to float32 rounding).
            Needs ``model.trunk`` / ``model.head``; ignored for models without them.
        thresholds: the ``(metres, degrees)`` pairs of the recall that validation and test
            report (``val/recall_0.25m_2deg`` ...); default the outdoor pairs
            :data:`~robustloc.metrics.OUTDOOR_THRESHOLDS`. The Hydra apps set it from the data
            config's family (``conf/thresholds/``). ``test`` adds the pairs of the other
            families (:func:`~robustloc.metrics.with_every_family`) and the areas under the
            recall curve up to :data:`~robustloc.metrics.AUC_BOUNDS`.
        frozen_stages: freeze stages ``0..frozen_stages`` of ``model.backbone`` (0 is the stem;
            -1: none): no gradients, fixed BatchNorm statistics
            (:meth:`~robustloc.models.ResNetBackbone.freeze`). For a pretrained trunk.
        frozen_batchnorm: keep the running statistics of every BatchNorm of the trunk fixed.
        channels_last: keep the network's weights in channels-last memory order (faster
            convolutions on CPUs; other float32 rounding).
    """

    def __init__(
        self,
        model: nn.Module,
        loss: nn.Module | None = None,
        optimizer: OptimizerCallable | None = None,
        scheduler: LRSchedulerCallable | None = None,
        scheduler_interval: str = "epoch",
        monitor: str | None = "val/t_median",
        trajectory_dir: str | None = None,
        figures: bool = True,
        shared_trunk: bool = True,
        thresholds: list[tuple[float, float]] | None = None,
        frozen_stages: int = -1,
        frozen_batchnorm: bool = False,
        channels_last: bool = False,
    ) -> None:
        super().__init__()
        if scheduler_interval not in ("epoch", "step"):
            raise ValueError(f"scheduler_interval must be 'epoch' or 'step', got "
                             f"{scheduler_interval!r}")
        self.save_hyperparameters(ignore=["model", "loss", "optimizer", "scheduler"])
        self.model = model
        if frozen_stages >= 0 or frozen_batchnorm:
            backbone = getattr(model, "backbone", None)
            if not hasattr(backbone, "freeze"):
                raise ValueError(f"frozen_stages / frozen_batchnorm: {type(model).__name__} has "
                                 "no ResNet trunk (model.backbone) to freeze")
            backbone.freeze(frozen_stages, frozen_batchnorm)
        if channels_last:
            model.to(memory_format=torch.channels_last)
        self.loss = loss if loss is not None else RobustLocLoss()
        self.optimizer_factory = optimizer if optimizer is not None else default_optimizer()
        self.scheduler_factory = scheduler
        self.scheduler_interval = scheduler_interval
        self.monitor = monitor
        self.trajectory_dir = trajectory_dir
        self.figures = figures
        self.shared = SharedTrunk() if shared_trunk and has_split(model) else None
        self.stats: PoseStats | None = None
        self.thresholds = [tuple(p) for p in (thresholds if thresholds is not None
                                              else OUTDOOR_THRESHOLDS)]
        self.val_errors = PoseErrors(self.thresholds)
        self._test_rows: list[dict[str, torch.Tensor]] = []
        #: After ``test``: the frame indices scored per test sequence (gathered over processes);
        #: fewer than the sequence's frames when ``limit_test_batches`` stops the loop early.
        self.scored_frames: dict[str, np.ndarray] = {}
        #: After ``test``: the files of each test sequence (TUM truth and estimate, errors.csv)
        #: and their plot.
        self.written: list[Path] = []
        self.network_config: dict[str, Any] | None = None

    def describe(self, model: dict[str, Any], loss: dict[str, Any] | None,
                 data: dict[str, Any]) -> None:
        """Record the resolved config of the network (``{"_target_": ..., **arguments}``), of
        its loss (or None) and the data settings of
        :data:`~robustloc.inference.checkpoint.DATA_KEYS`, so that every checkpoint rebuilds the
        network alone (:mod:`robustloc.inference.checkpoint`). Plain values only."""
        if "_target_" not in model:
            raise ValueError(f"describe: the network's config names no _target_: {model}")
        self.network_config = {"model": dict(model), "loss": dict(loss) if loss else None,
                               "data": {k: data[k] for k in DATA_KEYS if k in data}}

    # ----------------------------------------------------------------------------- setup
    def setup(self, stage: str) -> None:
        datamodule = getattr(self.trainer, "datamodule", None)
        if datamodule is None:
            return
        size = getattr(datamodule, "crop_size", None) or getattr(datamodule, "image_size", None)
        minimum = getattr(self.model, "min_image_size", None)
        if isinstance(size, int) and isinstance(minimum, int) and size < minimum:
            why = ("the grid and self-cross graphs need a diffused feature map of 2 x 2 or more"
                   if minimum > MIN_IMAGE_SIZE else "below it the trunk's maps are mostly padding")
            raise ValueError(
                f"data.image_size: {size} px is too small for {type(self.model).__name__} "
                f"(at least {minimum} px: {why})"
            )
        stats = getattr(datamodule, "stats", None)
        if stats is not None:
            self.stats = stats

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # Plain lists: checkpoints then load with torch.load(weights_only=True).
        if self.stats is not None:
            checkpoint["pose_stats"] = self.stats.to_dict()
        checkpoint["rotation"] = self.model.rotation.name
        if self.network_config is not None:
            checkpoint[CONFIG_KEY] = self.network_config

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        saved = checkpoint.get("pose_stats")
        if saved is None:
            return
        stats = PoseStats.from_dict(saved, "checkpoint")
        if self.stats is not None and not (np.allclose(stats.mean, self.stats.mean)
                                           and np.allclose(stats.std, self.stats.std)):
            rank_zero_warn(
                "the checkpoint was trained with other translation statistics than this "
                f"datamodule's training split ({stats.source!r} vs {self.stats.source!r}); "
                "un-normalising with the checkpoint's, which the network was trained on"
            )
        self.stats = stats

    def _require_stats(self) -> PoseStats:
        if self.stats is None:
            raise RuntimeError(
                "no translation statistics: run with a PoseDataModule (its training split) or "
                "load a checkpoint written by robustloc (it stores them)"
            )
        return self.stats

    # -------------------------------------------------------------------------- training
    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.model(images)

    def _loss(self, outputs: dict[str, torch.Tensor], batch: dict[str, torch.Tensor]
              ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The loss against the batch's targets: ``t`` and the rotations of ``poses``
        (float64) encoded by the network's representation, in float32."""
        r = self.model.rotation.encode(batch["poses"][..., :3, :3]).to(batch["t"].dtype)
        return self.loss(outputs, batch["t"], r)

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        # The forward pass updates batch-norm statistics even when the loss turns out NaN;
        # keep a copy (a few thousand numbers) so that a NaN batch leaves no trace in last.ckpt.
        buffers = [b for b in self.model.buffers() if b.is_floating_point()]
        backup = [b.detach().clone() for b in buffers]
        outputs = self.model(batch["images"])
        total, components = self._loss(outputs, batch)
        bad = not bool(torch.isfinite(total.detach()))
        if self.trainer.strategy.reduce_boolean_decision(bad, all=False):
            with torch.no_grad():
                for b, saved in zip(buffers, backup, strict=True):
                    b.copy_(saved)
            parts = ", ".join(f"{k}={float(v):.4g}" for k, v in components.items())
            raise NonFiniteLossError(
                f"non-finite training loss ({float(total.detach()):.4g}; {parts}) at epoch "
                f"{self.current_epoch}, step {self.global_step}: this batch did not update the "
                "weights. Lower the learning rate or check the data, then resume from last.ckpt."
            )
        batch_size = batch["images"].shape[0]
        self.log("train/loss", total, prog_bar=True, batch_size=batch_size)
        # The components are detached; they include the loss's learned weights.
        self.log_dict({f"train/{k}": v for k, v in components.items()}, batch_size=batch_size)
        return total

    def on_before_optimizer_step(self, optimizer: torch.optim.Optimizer) -> None:
        # A finite loss with an inf gradient would still poison the weights (and last.ckpt).
        # Mixed precision skips such steps itself (its grad scaler), so leave those alone.
        if getattr(self.trainer.precision_plugin, "scaler", None) is not None:
            return
        grads = [p.grad for g in optimizer.param_groups for p in g["params"] if p.grad is not None]
        if not grads:
            return
        norm = torch.nn.utils.get_total_norm(grads)
        if self.trainer.strategy.reduce_boolean_decision(not bool(torch.isfinite(norm)),
                                                         all=False):
            raise NonFiniteLossError(
                f"non-finite gradient (norm {float(norm)}) at epoch {self.current_epoch}, step "
                f"{self.global_step}: the weights were not updated. Lower the learning rate or "
                "check the data, then resume from last.ckpt."
            )

    def configure_optimizers(self) -> Any:
        groups = [{"params": [p for p in m.parameters() if p.requires_grad]}
                  for m in (self.model, self.loss)]
        optimizer = self.optimizer_factory([g for g in groups if g["params"]])
        if self.scheduler_factory is None:
            return optimizer
        return {"optimizer": optimizer,
                "lr_scheduler": {"scheduler": self.scheduler_factory(optimizer),
                                 "interval": self.scheduler_interval,
                                 "monitor": self.monitor}}

    # ------------------------------------------------------------------------ evaluation
    def _evaluate(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        if self.shared is not None and "sequence" in batch and "frames" in batch:
            return self.shared(self.model, batch["images"], batch["sequence"], batch["frames"])
        return self.model(batch["images"])

    def _reset_shared(self) -> None:
        if self.shared is not None:
            self.shared.reset()

    def on_validation_epoch_start(self) -> None:
        self._reset_shared()

    def on_predict_epoch_start(self) -> None:
        self._reset_shared()

    def _centre_poses(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Loss and centre-frame poses of a batch: metres (float64) and unit quaternions."""
        outputs = self._evaluate(batch)
        total, _ = self._loss(outputs, batch)
        pred = outputs[self.model.output_level]
        c = pred.shape[1] // 2
        target = batch["poses"][:, c].double()
        pred_t, pred_q = decode_poses(pred[:, c], self.model.rotation, self._require_stats())
        return {
            "loss": total,
            "pred_t": pred_t,
            "pred_q": pred_q,
            "gt_t": target[:, :3, 3],
            "gt_q": matrix_to_quaternion(target[:, :3, :3]),
        }

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        p = self._centre_poses(batch)
        self.val_errors.update(p["pred_t"], p["pred_q"], p["gt_t"], p["gt_q"])
        self.log("val/loss", p["loss"], batch_size=batch["images"].shape[0], sync_dist=True)

    def on_validation_epoch_end(self) -> None:
        if self.val_errors.update_count:
            self.log_dict({f"val/{k}": v for k, v in self.val_errors.compute().items()})
        self.val_errors.reset()

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        p = self._centre_poses(batch)
        self.log("test/loss", p["loss"], batch_size=batch["images"].shape[0], sync_dist=True)
        c = batch["images"].shape[1] // 2
        self._test_rows.append({
            # int64: 4Seasons' nanosecond timestamps are not exact in float64.
            "keys": torch.stack([batch["sequence"].reshape(-1), batch["frames"][:, c],
                                 batch["timestamps"][:, c]], dim=-1).long(),
            "poses": torch.cat([p["pred_t"], p["pred_q"], p["gt_t"], p["gt_q"]], dim=-1),
        })

    def on_test_epoch_start(self) -> None:
        self._reset_shared()
        self._test_rows = []
        self.scored_frames = {}

    def on_test_epoch_end(self) -> None:
        if not self._test_rows:
            return
        keys = torch.cat([r["keys"] for r in self._test_rows])
        poses = torch.cat([r["poses"] for r in self._test_rows])
        self._test_rows = []
        keys = self.all_gather(keys).reshape(-1, 3).cpu().numpy()
        poses = self.all_gather(poses).reshape(-1, 14).cpu().numpy()
        per_sequence = self._split_by_sequence(keys, poses)
        self.scored_frames = {name: rows["frames"] for name, rows in per_sequence.items()}
        # Scored on the gathered, de-duplicated rows: every test frame counts exactly once.
        # A test reports every family's recall and the areas, whatever its data's family.
        scoring = {"thresholds": with_every_family(self.thresholds), "auc_bounds": AUC_BOUNDS,
                   "sync_on_compute": False}
        overall = PoseErrors(**scoring)
        for name, rows in per_sequence.items():
            metric = PoseErrors(**scoring)
            tensors = [torch.from_numpy(rows[k]) for k in ("pred_t", "pred_q", "gt_t", "gt_q")]
            metric.update(*tensors)
            overall.update(*tensors)
            self.log_dict({f"test/{name}/{k}": v for k, v in metric.compute().items()})
            # The very errors scored, frame by frame, for <sequence>.errors.csv.
            rows["t_err"], rows["r_err"] = (e.numpy() for e in metric.errors())
        self.log_dict({f"test/{k}": v for k, v in overall.compute().items()})
        if self.trainer.is_global_zero:
            self._write_trajectories(per_sequence)

    def _split_by_sequence(self, keys: np.ndarray,
                           poses: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
        """Rows ``keys`` (M, 3) = (sequence, frame, timestamp) and ``poses`` (M, 14) = pred t, q,
        gt t, q, grouped by sequence name and ordered by frame."""
        datamodule = getattr(self.trainer, "datamodule", None)
        dataset = getattr(datamodule, "test_dataset", None)
        names = list(getattr(dataset, "sequence_names", []))
        units = sequence_seconds(dataset)
        out = {}
        for name, rows in rows_by_sequence(keys[:, 0], keys[:, 1], names).items():
            p = poses[rows]
            out[name] = {"frames": keys[rows, 1], "timestamps": keys[rows, 2],
                         "pred_t": p[:, 0:3], "pred_q": p[:, 3:7],
                         "gt_t": p[:, 7:10], "gt_q": p[:, 10:14],
                         "seconds": units.get(name)}
        return out

    def _write_trajectories(self, per_sequence: dict[str, dict[str, np.ndarray]]) -> None:
        out_dir = Path(self.trajectory_dir or Path(self.trainer.log_dir
                                                   or self.trainer.default_root_dir)
                       / "trajectories")
        self.written = write_trajectories(out_dir, per_sequence)
        if not self.figures:
            for stale in ("trajectories.png", "cumulative_errors.png", "cumulative_errors.csv"):
                (out_dir / stale).unlink(missing_ok=True)
            return
        png = plot_trajectories({n: (r["gt_t"], r["pred_t"]) for n, r in per_sequence.items()},
                                out_dir / "trajectories.png", title="test trajectories")
        self.written.append(png)
        log_image(self.loggers, "test/trajectories", png, self.global_step)
        curves = [Curve(name, [rows["t_err"]], [rows["r_err"]])
                  for name, rows in per_sequence.items()]
        self.written += write_error_curves(out_dir / "cumulative_errors", {"test": curves},
                                           title="cumulative test errors")

    # ------------------------------------------------------------------------ prediction
    def predict_step(self, batch: dict[str, torch.Tensor] | torch.Tensor,
                     batch_idx: int) -> dict[str, torch.Tensor]:
        """Poses of every frame of every window: ``t`` (B, N, 3) metres float64, ``q`` (B, N, 4)
        unit quaternions, ``poses`` (B, N, 4, 4) camera-to-world float64; the batch's
        ``sequence``, ``frames`` and ``timestamps`` are passed through when present."""
        outputs = self._evaluate(batch) if isinstance(batch, dict) else self.model(batch)
        t, q = decode_poses(outputs[self.model.output_level], self.model.rotation,
                            self._require_stats())
        poses = torch.zeros(*t.shape[:-1], 4, 4, dtype=torch.float64, device=t.device)
        poses[..., :3, :3] = quaternion_to_matrix(q)
        poses[..., :3, 3] = t
        poses[..., 3, 3] = 1.0
        out = {"t": t, "q": q, "poses": poses}
        if isinstance(batch, dict):
            out.update({k: batch[k] for k in ("sequence", "frames", "timestamps") if k in batch})
        return out


def log_image(loggers: list, key: str, png: Path, step: int) -> None:
    """Hand a saved PNG to the loggers that show images (wandb, TensorBoard); the CSV logger
    keeps the file on disk only."""
    for logger in loggers:
        if isinstance(logger, WandbLogger):
            logger.log_image(key=key, images=[str(png)], step=step)
        elif isinstance(logger, TensorBoardLogger):
            image = np.asarray(Image.open(png).convert("RGB"))
            logger.experiment.add_image(key, image, global_step=step, dataformats="HWC")
