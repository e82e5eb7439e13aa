"""Checkpoint safety: a crash, Ctrl-C or a NaN loss still leaves a resumable ``last.ckpt``."""

from __future__ import annotations

import os
from pathlib import Path

import lightning.pytorch as pl
from lightning.pytorch.callbacks import Callback
from lightning.pytorch.trainer.states import TrainerFn
from lightning.pytorch.utilities import rank_zero_info

__all__ = ["LastCheckpointOnException"]


class LastCheckpointOnException(Callback):
    """On an exception during ``fit``, save the current state to ``<dirpath>/<filename>.ckpt``.

    Unlike Lightning's ``OnExceptionCheckpoint`` the file is kept after teardown, so it can be
    the same ``last.ckpt`` that ``ModelCheckpoint(save_last=True)`` writes: resuming from it
    continues at the interrupted step. Exceptions outside ``fit`` (e.g. in ``test``, where the
    best weights are loaded) leave the file alone. The NaN checks of
    :class:`~robustloc.lit.RobustLocModule` raise before the optimiser step, so the saved weights
    are the last finite ones. (A plain ``Callback``, not a ``Checkpoint``: Lightning takes the
    first ``Checkpoint`` callback as the one that knows the best model.)
    """

    def __init__(self, dirpath: str | os.PathLike, filename: str = "last") -> None:
        super().__init__()
        if not filename:
            raise ValueError("LastCheckpointOnException: filename cannot be empty")
        self.dirpath = Path(dirpath)
        self.filename = filename

    @property
    def ckpt_path(self) -> Path:
        return self.dirpath / f"{self.filename}.ckpt"

    def on_exception(self, trainer: pl.Trainer, pl_module: pl.LightningModule,
                     exception: BaseException) -> None:
        if trainer.state.fn != TrainerFn.FITTING:
            return
        trainer.save_checkpoint(self.ckpt_path)
        rank_zero_info(
            f"robustloc: training stopped at epoch {trainer.current_epoch}, step "
            f"{trainer.global_step} by {type(exception).__name__}: {exception}\n"
            f"robustloc: saved the state to {self.ckpt_path}; resume with "
            f"ckpt_path={self.ckpt_path}"
        )
