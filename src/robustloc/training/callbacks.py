"""Callbacks: ``last.ckpt``, the latest state, every few steps, at the end and on a crash, Ctrl-C
or NaN loss; TUM files of predictions; attention statistics in training."""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import BasePredictionWriter, Callback, ModelCheckpoint
from lightning.pytorch.trainer.states import TrainerFn
from lightning.pytorch.utilities import rank_zero_info
from lightning.pytorch.utilities.exceptions import SIGTERMException

from robustloc.data.dataset import sequence_seconds
from robustloc.data.sampling import ResumableLoader
from robustloc.models.diffusion import GraphAttention
from robustloc.training.checkpoint_io import CheckpointWriteError, remove_stale_temporaries
from robustloc.trajectory import rows_by_sequence, write_trajectories

__all__ = ["LastCheckpointOnException", "LatestCheckpoint", "Preempted", "TUMPredictionWriter",
           "preempting_signal"]


class Preempted(SIGTERMException):
    """A job stopped by a signal (SIGUSR1 in training, SIGTERM before Lightning handles it); its
    exit status is 128 + the signal number."""

    def __init__(self, signum: int) -> None:
        super().__init__(128 + signum)
        self.signum = signum


def preempting_signal(exc: BaseException) -> signal.Signals | None:
    """The signal that stopped training with ``exc``: Lightning raises ``SIGTERMException`` on
    SIGTERM, :class:`LastCheckpointOnException` raises :class:`Preempted` on its
    ``stop_signals``; ``None`` for any other exception."""
    if isinstance(exc, Preempted):
        return signal.Signals(exc.signum)
    if isinstance(exc, SIGTERMException):
        return signal.SIGTERM
    return None


class LatestCheckpoint(ModelCheckpoint):
    """``<dirpath>/<filename>.ckpt``: the latest training state, rewritten every
    ``every_n_train_steps`` optimiser steps and at the end of ``fit``, whatever the best model.

    A second ``ModelCheckpoint`` beside the one that keeps the best model, so that the latest
    state never waits for a new best. A ``kill -9`` loses at most ``every_n_train_steps`` steps.
    Each write is atomic with the trainer's
    :class:`~robustloc.training.checkpoint_io.AtomicCheckpointIO` plugin (every ``conf/trainer``
    config and the Lightning CLI give it) and the file name is fixed (no ``-v1`` versions), so a
    resume in place keeps rewriting the same file; temporary files of a writer killed mid-write
    are removed at setup.

    A save at a step whose validation follows (the periodic one at the end of an epoch) is taken
    again after that validation: the best checkpoint it names may since have been replaced, and
    deleted. A ``fit`` that trains no step (the resume of a finished run) writes nothing.
    """

    def __init__(self, dirpath: str | os.PathLike | None = None, filename: str = "last",
                 every_n_train_steps: int = 100) -> None:
        if every_n_train_steps < 1:
            raise ValueError(f"LatestCheckpoint: every_n_train_steps must be >= 1, got "
                             f"{every_n_train_steps}")
        if not filename:
            raise ValueError("LatestCheckpoint: filename cannot be empty")
        super().__init__(dirpath=dirpath, save_top_k=0, save_last=True,
                         every_n_train_steps=every_n_train_steps, enable_version_counter=False)
        self.CHECKPOINT_NAME_LAST = filename
        self._start_step: int | None = None
        self._saved_bests: list[str] = []

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        super().setup(trainer, pl_module, stage)
        # After every other checkpoint callback, so that a save after validation names the best
        # checkpoint that validation just chose.
        callbacks = trainer.callbacks
        if any(isinstance(c, ModelCheckpoint) for c in callbacks[callbacks.index(self) + 1:]):
            callbacks.remove(self)
            callbacks.append(self)
        if trainer.is_global_zero and self.dirpath:
            remove_stale_temporaries(self.dirpath)

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        super().on_train_start(trainer, pl_module)
        # The resumed state is already in the file: a resume that trains no step leaves it
        # byte for byte as it was.
        self._start_step = self._last_global_step_saved = trainer.global_step

    def _bests(self, trainer: pl.Trainer) -> list[str]:
        return [c.best_model_path for c in trainer.checkpoint_callbacks if c is not self]

    def _save_checkpoint(self, trainer: pl.Trainer, filepath: str) -> None:
        super()._save_checkpoint(trainer, filepath)
        self._saved_bests = self._bests(trainer)

    def _save_again_if_best_changed(self, trainer: pl.Trainer) -> None:
        # The best checkpoint callbacks save at validation end or at the epoch's end (after its
        # validation), both after this step's periodic save.
        if (trainer.state.fn == TrainerFn.FITTING and not trainer.sanity_checking
                and self._last_global_step_saved == trainer.global_step != self._start_step
                and self._bests(trainer) != self._saved_bests):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))

    def on_validation_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        super().on_validation_end(trainer, pl_module)
        self._save_again_if_best_changed(trainer)

    def on_train_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        super().on_train_epoch_end(trainer, pl_module)
        self._save_again_if_best_changed(trainer)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        # Also under fast_dev_run (which skips the periodic saves), as Lightning's save_last does.
        if self._last_global_step_saved != trainer.global_step:
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))


class LastCheckpointOnException(Callback):
    """On an exception or a stopping signal during ``fit``, save the current state to
    ``<dirpath>/<filename>.ckpt``.

    Lightning turns SIGTERM into a ``SIGTERMException`` after the current step (its metrics
    logged, its validation run); each of ``stop_signals`` (default SIGUSR1, which SLURM sends
    ahead of the time limit with ``--signal``) does the same here, raising :class:`Preempted` as
    the next step begins (a signal after the last step stops nothing). Both are exceptions like
    any other for this callback: the state is saved and training stops.

    Unlike Lightning's ``OnExceptionCheckpoint`` the file is kept after teardown, so it can be
    the same ``last.ckpt`` that :class:`LatestCheckpoint` writes: resuming from it continues at
    the interrupted step. Only a run that has trained since it started saves: an exception in
    setup, or before the first step, leaves an existing file (e.g. the one being resumed from)
    byte for byte as it was and writes nothing. Exceptions outside ``fit`` (e.g. in ``test``,
    where the best weights are loaded) and a failed checkpoint write leave the file alone. The
    NaN checks of :class:`~robustloc.training.module.RobustLocModule` raise before the
    optimiser step, so the saved weights are the last finite ones. (A plain ``Callback``, not a
    ``Checkpoint``: Lightning takes the first ``Checkpoint`` callback as the one that knows the
    best model.)
    """

    def __init__(self, dirpath: str | os.PathLike | None = None, filename: str = "last",
                 stop_signals: Sequence[str] = ("SIGUSR1",)) -> None:
        super().__init__()
        if not filename:
            raise ValueError("LastCheckpointOnException: filename cannot be empty")
        unknown = [name for name in stop_signals if not isinstance(
            getattr(signal, name, None), signal.Signals)]
        if unknown:
            raise ValueError(f"LastCheckpointOnException.stop_signals: unknown signals {unknown}")
        self.dirpath = Path(dirpath) if dirpath is not None else None
        self.filename = filename
        self.stop_signals = list(stop_signals)
        self._start_step: int | None = None
        self._received: int | None = None
        self._previous: dict[int, Any] = {}
        self._unfinished = 0
        #: The command that resumes this run from a saved ``last.ckpt`` (set by the command that
        #: runs it, which knows its own arguments); printed when the state is saved.
        self.resume_command: Callable[[Path], str] | None = None

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        self._start_step = None

    def on_train_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._start_step = trainer.global_step
        self._received = None
        if threading.current_thread() is not threading.main_thread():
            return
        for name in self.stop_signals:
            signum = getattr(signal, name)
            # Under SLURM with auto-requeue Lightning handles SIGUSR1 itself (it saves
            # hpc_ckpt_<n>.ckpt and requeues the job): leave any handler already there alone.
            if signal.getsignal(signum) in (None, signal.SIG_DFL):
                self._previous[signum] = signal.signal(signum, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self._received = signum

    def on_train_batch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule,
                             batch: Any, batch_idx: int) -> None:
        # Not at the end of the signalled step: Lightning logs that step's metrics (and runs a
        # validation due) after on_train_batch_end, so raising there lost its metrics row. This
        # batch is loaded and unused: the resume draws it again (see on_exception). All
        # processes stop at the same step, as Lightning does for SIGTERM.
        if trainer.strategy.reduce_boolean_decision(self._received is not None, all=False):
            raise Preempted(self._received or signal.SIGUSR1)

    def teardown(self, trainer: pl.Trainer, pl_module: pl.LightningModule, stage: str) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous = {}

    def on_save_checkpoint(self, trainer: pl.Trainer, pl_module: pl.LightningModule,
                           checkpoint: dict[str, Any]) -> None:
        # Lightning counts one more logged step when it resumes from a checkpoint that was not
        # taken between steps; for a step cut short that count is already right, so the logger's
        # steps of the resumed run would be one ahead of the optimiser's.
        if self._unfinished:
            state = checkpoint["loops"]["fit_loop"]["epoch_loop.state_dict"]
            state["_batches_that_stepped"] -= self._unfinished

    def ckpt_path(self, trainer: pl.Trainer) -> Path:
        """``<dirpath>/<filename>.ckpt``; without ``dirpath``, the folder of the trainer's
        ``ModelCheckpoint`` (as resolved by its setup) or ``<default_root_dir>/checkpoints``."""
        dirpath = self.dirpath or getattr(trainer.checkpoint_callback, "dirpath", None)
        return Path(dirpath or Path(trainer.default_root_dir) / "checkpoints") / (
            f"{self.filename}.ckpt")

    def on_exception(self, trainer: pl.Trainer, pl_module: pl.LightningModule,
                     exception: BaseException) -> None:
        if (trainer.state.fn != TrainerFn.FITTING or isinstance(exception, CheckpointWriteError)
                or self._start_step is None or trainer.global_step == self._start_step):
            return
        # A step interrupted before it finished (Ctrl-C, a crash, a NaN loss) did not use its
        # batch: the resumed run is to draw it again.
        progress = trainer.fit_loop.epoch_loop.batch_progress.current
        self._unfinished = progress.ready - progress.processed
        loaders = trainer.train_dataloader
        loaders = loaders.values() if isinstance(loaders, dict) else (
            loaders if isinstance(loaders, list | tuple) else [loaders])
        for loader in loaders:
            if isinstance(loader, ResumableLoader):
                loader.rewind(self._unfinished)
        path = self.ckpt_path(trainer)
        try:
            trainer.save_checkpoint(path)
        finally:
            self._unfinished = 0
        what = f"{type(exception).__name__}: {exception}" if str(exception) else (
            type(exception).__name__)
        resume = (self.resume_command(path) if self.resume_command is not None
                  else f"the same command with ckpt_path={path}")
        rank_zero_info(
            f"robustloc: training stopped at epoch {trainer.current_epoch}, step "
            f"{trainer.global_step} by {what}\n"
            f"robustloc: saved the state to {path}; resume with:\n  {resume}"
        )


class TUMPredictionWriter(BasePredictionWriter):
    """Write ``predict`` outputs as TUM trajectories, one file per sequence.

    Takes the centre frame ``N // 2`` of every window (each frame of a sequence is the centre of
    one window) from the dicts that
    :meth:`~robustloc.training.module.RobustLocModule.predict_step` returns, to
    ``<output_dir>/<sequence>.pred.tum`` (``<sequence>.pred.rank<r>.tum`` per process when
    distributed). ``output_dir`` defaults to ``<trainer.log_dir>/predictions``.
    """

    def __init__(self, output_dir: str | None = None) -> None:
        super().__init__(write_interval="epoch")
        self.output_dir = output_dir
        #: The TUM files of the last ``predict``.
        self.written: list[Path] = []

    def write_on_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule,
                           predictions: Sequence[Any], batch_indices: Sequence[Any]) -> None:
        outputs = [p for p in predictions if isinstance(p, dict) and "sequence" in p]
        if not outputs:
            return
        c = outputs[0]["t"].shape[1] // 2
        seq = torch.cat([o["sequence"].reshape(-1) for o in outputs]).cpu().numpy()
        frame = torch.cat([o["frames"][:, c] for o in outputs]).cpu().numpy()
        stamp = torch.cat([o["timestamps"][:, c] for o in outputs]).cpu().numpy()
        t = torch.cat([o["t"][:, c] for o in outputs]).cpu().numpy()
        q = torch.cat([o["q"][:, c] for o in outputs]).cpu().numpy()
        dataset = getattr(getattr(trainer, "datamodule", None), "predict_dataset", None)
        names = list(getattr(dataset, "sequence_names", []))
        units = sequence_seconds(dataset)
        out_dir = Path(self.output_dir or Path(trainer.log_dir or trainer.default_root_dir)
                       / "predictions")
        suffix = f".rank{trainer.global_rank}" if trainer.world_size > 1 else ""
        self.written = write_trajectories(out_dir, {
            name: {"timestamps": stamp[rows], "pred_t": t[rows], "pred_q": q[rows],
                   "seconds": units.get(name)}
            for name, rows in rows_by_sequence(seq, frame, names).items()}, suffix)


class AttentionStats(Callback):
    """Every ``every_n_steps`` training steps, the attention of the network's graph-attention
    passes (:class:`robustloc.models.diffusion.GraphAttention`) on that step's batch, logged as
    ``attention/<module>/entropy`` (the mean softmax entropy of a node's weights, nats; uniform
    over L nodes: log L) and ``attention/<module>/self_weight`` (the mean weight a node keeps on
    itself: near 1, the graph passes nothing between nodes). Averaged over every call of a pass
    within the step (a neural ODE calls it once per function evaluation). A network without
    such passes (the base model) logs nothing."""

    def __init__(self, every_n_steps: int = 50) -> None:
        if every_n_steps < 1:
            raise ValueError(f"every_n_steps: expected at least 1, got {every_n_steps}")
        self.every_n_steps = every_n_steps
        self._hooks: list[Any] = []
        self._sums: dict[str, list[float]] = {}

    def on_train_batch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule,
                             batch: Any, batch_idx: int) -> None:
        if trainer.global_step % self.every_n_steps:
            return
        for name, module in pl_module.named_modules():
            if isinstance(module, GraphAttention):
                self._hooks.append(module.register_forward_hook(self._hook(name)))

    def _hook(self, name: str):
        def record(module: Any, args: tuple, output: torch.Tensor) -> None:
            x, mask = args
            with torch.no_grad():
                p = module.weights(x.detach(), mask)
                entropy = torch.special.entr(p).sum(-1).mean()
                self_weight = p.diagonal(dim1=-2, dim2=-1).mean()
            sums = self._sums.setdefault(name, [0.0, 0.0, 0])
            sums[0] += float(entropy)
            sums[1] += float(self_weight)
            sums[2] += 1
        return record

    def on_train_batch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule,
                           outputs: Any, batch: Any, batch_idx: int) -> None:
        for hook in self._hooks:
            hook.remove()
        self._hooks = []
        for name, (entropy, self_weight, calls) in self._sums.items():
            pl_module.log(f"attention/{name}/entropy", entropy / calls, on_step=True,
                          on_epoch=False)
            pl_module.log(f"attention/{name}/self_weight", self_weight / calls, on_step=True,
                          on_epoch=False)
        self._sums = {}
