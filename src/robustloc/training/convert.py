"""``robustloc-convert``: turn a checkpoint of the authors' released code (github
sijieaaa/RobustLoc) into a robustloc checkpoint that ``robustloc-eval`` and ``robustloc-stream``
read.

::

    robustloc-convert --from reference logs/RobotCar_loop/models/epoch_299.pth.tar \\
        --pose-stats RobotCar/loop/pose_stats.txt --out converted/model.ckpt

The network is ``RobustLoc(flavor="reference")`` with the backbone, heads, vector blocks and
decoder width read from their keys (``robustloc.models.reference_weights``). Written:

- ``--out``: a Lightning checkpoint ``{"state_dict": {"model.<key>": ..., "loss.alpha" ..
  "loss.lam"}, "pose_stats": {"mean", "std", "source"}, "rotation": "logq", "epoch",
  "global_step": 0, "pytorch-lightning_version", "converted_from": {"format", "file", "epoch",
  "ignored"}, "robustloc_config": {"model", "loss", "data"}}``, loadable with
  ``torch.load(weights_only=True)``. The loss weights come from their ``criterion_state_dict``
  (``sax``, ``saq``, ``srx``, ``srq``) when the file holds it, else the preset's initial values.
  ``pose_stats`` is written only with ``--pose-stats`` (their ``pose_stats.txt``: a row of
  translation means and a row of standard deviations, or a robustloc ``pose_stats.json``); the
  network's translations are normalised with the statistics it was trained with, so pass them:
  without, ``robustloc-eval`` un-normalises with the training split of the data it runs on and
  ``robustloc-stream`` refuses the checkpoint.
  The checkpoint records the network (``model._target_`` and its arguments), its loss and the
  window (``data.n_frames``, ``data.skip``, ``data.crop_size``; theirs by default: 5 frames,
  skip 10, 128 px crops), so the commands that read it need nothing else
  (:mod:`robustloc.inference.checkpoint`).
- ``--config-out`` (default ``config.yaml`` beside ``--out``): the same network and window as a
  readable YAML.

Evaluate it as any checkpoint, e.g. ``robustloc-eval ckpt_path=converted/model.ckpt
data=robotcar_loop_within_day``. Errors are one line on stderr and exit status 1.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from robustloc.options import positive_int

if TYPE_CHECKING:
    import torch

    from robustloc.data.poses import PoseStats
    from robustloc.losses import RobustLocLoss

# torch, Lightning and the networks are imported by the functions that use them, so that
# --help and argument errors answer without loading them.

__all__ = ["convert_reference", "main"]

FORMATS = ("reference",)


def read_pose_stats(path: str | os.PathLike) -> PoseStats:
    """Translation statistics from the authors' ``pose_stats.txt`` (2 rows of 3 numbers: mean,
    standard deviation) or a robustloc ``pose_stats.json``."""
    import numpy as np

    from robustloc.data.poses import PoseStats

    path = Path(path)
    if path.suffix == ".json":
        return PoseStats.load(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: pose stats file not found")
    try:
        rows = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as err:
        raise ValueError(f"{path}: not a text file of numbers ({err})") from None
    if rows.shape != (2, 3):
        raise ValueError(f"{path}: expected 2 rows (mean, std) of 3 numbers, got shape "
                         f"{rows.shape}")
    return PoseStats(rows[0], rows[1], str(path))


def _loss_state(payload: object, loss: RobustLocLoss, where: Path) -> dict[str, torch.Tensor]:
    import torch

    from robustloc.models.reference_weights import REFERENCE_LOSS_KEYS

    criterion = payload.get("criterion_state_dict") if isinstance(payload, dict) else None
    if criterion:
        for theirs, ours in REFERENCE_LOSS_KEYS.items():
            value = criterion.get(theirs)
            if not isinstance(value, torch.Tensor) or value.numel() != 1:
                raise ValueError(f"{where}: criterion_state_dict['{theirs}'] missing or not a "
                                 "single number")
            getattr(loss, ours).data.fill_(float(value))
    return {f"loss.{k}": v.detach().clone() for k, v in loss.state_dict().items()}


def convert_reference(source: str | os.PathLike, out: str | os.PathLike,
                      pose_stats: PoseStats | None = None, config_out: str | os.PathLike | None
                      = None, data: dict | None = None) -> dict:
    """Convert the authors' checkpoint ``source`` (see the module docstring); returns the
    written checkpoint."""
    import lightning
    import torch
    import yaml

    from robustloc.inference.checkpoint import CONFIG_KEY
    from robustloc.losses import RobustLocLoss
    from robustloc.models import RobustLoc, load_reference_state_dict
    from robustloc.models.reference_weights import (
        reference_model_settings,
        unwrap_reference_checkpoint,
    )

    source, out = Path(source), Path(out)
    if not source.is_file():
        raise FileNotFoundError(f"{source}: checkpoint not found")
    try:
        payload = torch.load(source, map_location="cpu", weights_only=True)
    except Exception as err:
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise ValueError(f"{source}: not a readable torch checkpoint ({first})") from None
    try:
        state = unwrap_reference_checkpoint(payload)
        settings = reference_model_settings(state)
        model = RobustLoc(**settings)
        ignored = load_reference_state_dict(model, state)
    except ValueError as err:
        raise ValueError(f"{source}: {err}") from None
    loss = RobustLocLoss(relative_rotation=False)
    state_dict = {f"model.{k}": v for k, v in model.state_dict().items()}
    state_dict.update(_loss_state(payload, loss, source))
    epoch = payload.get("epoch", 0) if isinstance(payload, dict) else 0
    checkpoint = {
        "state_dict": state_dict,
        "rotation": model.rotation.name,
        "epoch": int(epoch),
        "global_step": 0,
        "pytorch-lightning_version": lightning.__version__,
        "converted_from": {"format": "reference", "file": str(source), "epoch": int(epoch),
                           "ignored": ignored},
    }
    if pose_stats is not None:
        checkpoint["pose_stats"] = pose_stats.to_dict()
    config = {"model": {"_target_": "robustloc.models.RobustLoc", **settings},
              "data": {"n_frames": 5, "skip": 10, "crop_size": 128, **(data or {})}}
    checkpoint[CONFIG_KEY] = {**config, "loss": {"_target_": "robustloc.losses.RobustLocLoss",
                                                 "relative_rotation": False}}
    config_path = Path(config_out) if config_out is not None else out.parent / "config.yaml"
    out.parent.mkdir(parents=True, exist_ok=True)
    config_path.parent.mkdir(parents=True, exist_ok=True)
    _replace(out, lambda f: torch.save(checkpoint, f))
    header = f"# Written by robustloc-convert from {source}: the network and window of {out}.\n"
    _replace(config_path, lambda f: f.write((header + yaml.safe_dump(config, sort_keys=False))
                                            .encode()))
    return checkpoint


def _replace(path: Path, write) -> None:
    """Write through a temporary file in the same folder, so no half-written file is left."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="robustloc-convert",
        description="Convert a checkpoint of the authors' RobustLoc code into a robustloc one.")
    p.add_argument("--from", dest="format", choices=FORMATS, required=True,
                   help="the checkpoint's origin: 'reference' = github sijieaaa/RobustLoc")
    p.add_argument("source", help="their checkpoint (epoch_<n>.pth.tar or a state dict)")
    p.add_argument("--out", required=True, help="the robustloc .ckpt to write")
    p.add_argument("--pose-stats", help="their pose_stats.txt (mean row, std row) or a "
                                        "robustloc pose_stats.json")
    p.add_argument("--config-out", help="where to write the network config (default: "
                                        "config.yaml beside --out)")
    p.add_argument("--force", action="store_true", help="overwrite an existing config file")
    p.add_argument("--n-frames", type=positive_int, default=5,
                   help="frames per window (theirs: 5 for RobotCar loop, 7 for full)")
    p.add_argument("--skip", type=positive_int, default=10, help="frames between window frames")
    p.add_argument("--crop-size", type=positive_int, default=128, help="centre crop in pixels")
    p.add_argument("--image-size", type=positive_int, help="shorter side after resizing")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``robustloc-convert``; returns the exit status."""
    args = _parser().parse_args(argv)
    out = Path(args.out)
    config_out = Path(args.config_out) if args.config_out else out.parent / "config.yaml"
    data = {"n_frames": args.n_frames, "skip": args.skip, "crop_size": args.crop_size}
    if args.image_size:
        data["image_size"] = args.image_size
    try:
        if args.n_frames % 2 == 0:
            raise ValueError(f"--n-frames {args.n_frames}: an odd number expected (the pose is "
                             "read at the window's centre frame)")
        if args.image_size is not None and args.crop_size > args.image_size:
            raise ValueError(f"--crop-size {args.crop_size}: larger than --image-size "
                             f"{args.image_size}")
        if config_out.exists() and not args.force:
            raise ValueError(f"{config_out}: exists; pass --force to overwrite it or "
                             "--config-out another path")
        stats = read_pose_stats(args.pose_stats) if args.pose_stats else None
        checkpoint = convert_reference(args.source, out, stats, config_out, data)
    except (OSError, ValueError) as err:
        print(f"robustloc-convert: {err}", file=sys.stderr)
        return 1
    ignored = len(checkpoint["converted_from"]["ignored"])
    print(f"robustloc-convert: {args.source} -> {out} and {config_out} ({ignored} tensors their "
          "network never reads left out)", file=sys.stderr)
    if stats is None:
        print("robustloc-convert: no --pose-stats: robustloc-stream cannot use this checkpoint "
              "and robustloc-eval un-normalises with its data's training split", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
