"""Atomic checkpoint writes: the ``AtomicCheckpointIO`` plugin of every trainer config
(``conf/trainer``, ``Trainer(plugins=[AtomicCheckpointIO()])``), its one-line write error, and the
removal of the temporary files a killed writer left behind."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import torch
from lightning.fabric.plugins import TorchCheckpointIO
from lightning.pytorch.utilities import rank_zero_info

from robustloc.atomic import atomic_path

__all__ = ["AtomicCheckpointIO", "CheckpointWriteError", "remove_stale_temporaries"]


class CheckpointWriteError(RuntimeError):
    """A checkpoint could not be written; the message is one line naming the file."""


def _free_space(folder: Path) -> str:
    try:
        return f"{shutil.disk_usage(folder).free / 2**20:.1f} MiB free"
    except OSError:
        return "free space unknown"


def remove_stale_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Remove the temporary checkpoints (``.<name>.ckpt.<random>.tmp.ckpt``, see
    :func:`~robustloc.atomic.atomic_path`) that a writer killed mid-write left in ``folder``;
    the removed paths. Only for a folder no other process writes (the run folder is locked)."""
    folder = Path(folder)
    stale = sorted(folder.glob(".*.ckpt.*.tmp.ckpt")) if folder.is_dir() else []
    for path in stale:
        path.unlink(missing_ok=True)
    if stale:
        rank_zero_info(f"robustloc: removed {len(stale)} unfinished checkpoint write(s) of a "
                       f"killed run from {folder}")
    return stale


class AtomicCheckpointIO(TorchCheckpointIO):
    """``torch.save`` to a temporary file beside the checkpoint, then a rename onto it: a reader
    (or a resume after ``kill -9``) sees the previous checkpoint or the complete new one.
    Lightning's own writer stages the file in the system temporary folder (a copy, not a rename,
    across file systems) and ignores a permission error at the final move, so an unwritable
    checkpoint folder went unnoticed; here any failure raises :class:`CheckpointWriteError`
    naming the file and the free space, and the temporary file is removed. ``torch.save``
    reports a failed write (a full disk, a file size limit) as a ``RuntimeError``, not an
    ``OSError``, so both count as a failed write."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path: str | os.PathLike,
                        storage_options: Any | None = None) -> None:
        if storage_options is not None:
            raise TypeError("AtomicCheckpointIO.save_checkpoint takes no storage_options")
        try:
            with atomic_path(path) as tmp:
                torch.save(checkpoint, tmp)
        except (OSError, RuntimeError) as exc:
            reason = (exc.strerror if isinstance(exc, OSError) else None) or " ".join(
                str(exc).split()) or type(exc).__name__
            raise CheckpointWriteError(
                f"{path}: cannot write the checkpoint ({reason}; "
                f"{_free_space(Path(path).parent)})") from None
