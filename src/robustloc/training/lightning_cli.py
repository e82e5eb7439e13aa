"""Lightning CLI: ``robustloc fit|validate|test|predict [--config file.yaml] [--help]``.

The same classes as the Hydra apps (:class:`~robustloc.training.module.RobustLocModule`,
:class:`~robustloc.data.datamodule.PoseDataModule`), configured by their typed constructors.
``robustloc fit --print_config`` prints a complete YAML to start from. The rotation
representation is the network's alone (``--model.model.init_args.rotation``): the module
encodes the targets with it. Checkpoints record the
network, its loss and the window (:mod:`robustloc.inference.checkpoint`), so that
``robustloc validate|test|predict --ckpt_path x.ckpt`` rebuilds the network from the file alone
(the recorded values are defaults: a ``--config`` file and the command line win); they keep the best
``val/t_median`` and ``last.ckpt``, the latest state (every
``--last_checkpoint.every_n_train_steps`` steps, at the end, and on a crash, Ctrl-C or NaN
loss); metrics go to ``./lightning_logs/version_<n>/metrics.csv``; ``predict`` writes TUM files to
``<log_dir>/predictions``.
"""

from __future__ import annotations

import shlex
import sys
from functools import partial
from pathlib import Path
from typing import Any

from jsonargparse import Namespace
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import ArgsType, LightningArgumentParser, LightningCLI
from lightning.pytorch.utilities.exceptions import SIGTERMException

from robustloc.data.datamodule import PoseDataModule
from robustloc.data.layout import SceneNotFoundError
from robustloc.data.prepare.command import prepare_hint
from robustloc.inference.checkpoint import (
    DATA_KEYS,
    WINDOW_KEYS,
    checkpoint_config,
    run_config_path,
)
from robustloc.training.callbacks import (
    LastCheckpointOnException,
    LatestCheckpoint,
    TUMPredictionWriter,
    preempting_signal,
)
from robustloc.training.cli import SUBCOMMANDS
from robustloc.training.console import quiet_lightning_logs
from robustloc.training.module import RobustLocModule

__all__ = ["RobustLocCLI", "fit_data_differences", "main", "run_cli"]


def _resume_command(argv: list[str], ckpt: Path) -> str:
    """``robustloc fit`` with ``argv`` (the command's own arguments after ``fit``) and
    ``--ckpt_path <ckpt>`` in place of any given."""
    kept, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--ckpt_path":
            skip = True
        elif not arg.startswith("--ckpt_path="):
            kept.append(arg)
    return shlex.join(["robustloc", "fit", *kept, "--ckpt_path", str(ckpt)])


def fit_data_differences(ckpt_path: str | Path, datamodule: PoseDataModule) -> list[str]:
    """``"data.<key>: <here> here, <fit's> in the fit"`` for each of the window settings
    (:data:`~robustloc.inference.checkpoint.WINDOW_KEYS`) that ``datamodule`` sets otherwise
    than the checkpoint records (or, for a checkpoint without the record, the ``config.yaml`` of
    its run folder); empty without either."""
    ckpt_path = Path(ckpt_path)
    config = None if ckpt_path.is_file() else run_config_path(ckpt_path)
    if config is None and not ckpt_path.is_file():
        return []
    try:
        saved, _ = checkpoint_config(ckpt_path, config=config, required=False)
    except (OSError, ValueError):
        return []
    data = (saved or {}).get("data") or {}
    return [f"data.{key}: {getattr(datamodule, key, None)!r} here, {data[key]!r} in the fit"
            for key in WINDOW_KEYS if key in data and getattr(datamodule, key, None) != data[key]]


class RobustLocCLI(LightningCLI):
    """LightningCLI with robustloc's checkpointing and self-describing checkpoints."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        given = kwargs.get("args")
        #: The command line, for the resume command that a saved ``last.ckpt`` prints.
        self._given_args = list(sys.argv[1:] if given is None else given)
        super().__init__(*args, **kwargs)

    def before_fit(self) -> None:
        argv = [str(a) for a in self._given_args]
        after_fit = argv[argv.index("fit") + 1:] if "fit" in argv else argv
        for callback in self.trainer.callbacks:
            if isinstance(callback, LastCheckpointOnException):
                callback.resume_command = partial(_resume_command, after_fit)

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        parser.add_lightning_class_args(ModelCheckpoint, "checkpoint")
        parser.set_defaults({
            "checkpoint.monitor": "val/t_median",
            "checkpoint.mode": "min",
            "checkpoint.save_last": False,
            "checkpoint.filename": "best-epoch{epoch:03d}-step{step:07d}",
            "checkpoint.auto_insert_metric_name": False,
            "model.model": {"class_path": "robustloc.models.RobustLoc"},
            "model.loss": {"class_path": "robustloc.losses.RobustLocLoss"},
            "model.optimizer": {"class_path": "torch.optim.Adam",
                                "init_args": {"lr": 2e-4, "weight_decay": 5e-4}},
            "trainer.max_epochs": 300,
            # CSV by default (Lightning's own default is TensorBoard when it is installed).
            "trainer.logger": {"class_path": "lightning.pytorch.loggers.CSVLogger",
                               "init_args": {"save_dir": "."}},
            # The trainer configs' writer: a temporary file, then a rename; a failed write is one
            # line naming the file.
            "trainer.plugins": [{"class_path": "robustloc.training.checkpoint_io."
                                               "AtomicCheckpointIO"}],
        })
        parser.add_lightning_class_args(LatestCheckpoint, "last_checkpoint")
        parser.add_lightning_class_args(LastCheckpointOnException, "last_on_exception")
        parser.add_lightning_class_args(TUMPredictionWriter, "prediction_writer")

    def parse_arguments(self, parser: LightningArgumentParser, args: ArgsType) -> None:
        """Parse, and where ``--ckpt_path`` names a checkpoint, parse again with the network,
        loss and window it records (or its run folder's config records) as the defaults."""
        super().parse_arguments(parser, args)
        subcommand = self.config.get("subcommand")
        path = self.config[subcommand].get("ckpt_path") if subcommand else None
        if not path or not Path(path).is_file():
            return
        saved, _ = checkpoint_config(path, required=False)
        if saved is None:
            return
        defaults = {"model.model": _class_path(saved["model"])}
        if saved.get("loss"):
            defaults["model.loss"] = _class_path(saved["loss"])
        window = {k: v for k, v in (saved.get("data") or {}).items() if k in WINDOW_KEYS}
        defaults.update({f"data.{k}": v for k, v in window.items()})
        self._subcommand_parsers[subcommand].set_defaults(defaults)
        super().parse_arguments(parser, args)

    def after_instantiate_classes(self) -> None:
        config = self.config[self.subcommand] if self.subcommand else self.config
        module = config.model
        data = config.data.as_dict() if isinstance(config.data, Namespace) else {}
        self.model.describe(_target(module.model), _target(module.loss) if module.loss else None,
                            {k: data[k] for k in DATA_KEYS if data.get(k) is not None})


    def _warn_if_other_data(self) -> None:
        ckpt = (self.config.get(self.subcommand) or {}).get("ckpt_path")
        if not ckpt or not self.trainer.is_global_zero:
            return
        differences = fit_data_differences(ckpt, self.datamodule)
        if differences:
            print(f"robustloc {self.subcommand}: WARNING: {ckpt} was fitted with other data "
                  f"settings: {'; '.join(differences)}. The network sees other windows than it "
                  "was trained on; pass the fit's values (its --config) to score it as trained.",
                  file=sys.stderr, flush=True)

    def before_validate(self) -> None:
        self._warn_if_other_data()

    def before_test(self) -> None:
        self._warn_if_other_data()

    def before_predict(self) -> None:
        self._warn_if_other_data()

    def _print_written(self, what: str, paths: list[Path]) -> None:
        # Trainer.log_dir broadcasts from rank 0 under DDP: every rank must ask, or rank 0 waits
        # on processes that have left.
        log_dir = self.trainer.log_dir
        if not self.trainer.is_global_zero:
            return
        lines = [f"robustloc {what}: wrote"] + [f"  {p}" for p in paths]
        if log_dir:
            lines.append(f"  {log_dir} (metrics.csv, config.yaml)")
        print("\n".join(lines), flush=True)

    def after_fit(self) -> None:
        paths = [Path(c.best_model_path) for c in self.trainer.checkpoint_callbacks
                 if getattr(c, "best_model_path", "")]
        paths += [Path(c.last_model_path) for c in self.trainer.checkpoint_callbacks
                  if isinstance(c, LatestCheckpoint) and c.last_model_path]
        self._print_written("fit", paths)

    def after_test(self) -> None:
        self._print_written("test", list(getattr(self.model, "written", [])))

    def after_predict(self) -> None:
        written = [p for c in self.trainer.callbacks if isinstance(c, TUMPredictionWriter)
                   for p in c.written]
        self._print_written("predict", written)


def _class_path(node: dict[str, Any]) -> dict[str, Any]:
    """A recorded ``{"_target_": ..., **arguments}`` as jsonargparse's class_path / init_args."""
    args = {k: v for k, v in node.items() if k != "_target_"}
    return {"class_path": node["_target_"], "init_args": args}


def _target(node: Namespace) -> dict[str, Any]:
    """jsonargparse's class_path / init_args node as ``{"_target_": ..., **arguments}``."""
    plain = node.as_dict()
    return {"_target_": plain["class_path"], **(plain.get("init_args") or {})}


def run_cli(args: list[str] | None = None) -> RobustLocCLI:
    """Run ``robustloc`` with ``args`` (default: the command line) and return the CLI object
    (its ``trainer``, ``model``, ``datamodule``)."""
    quiet_lightning_logs()
    return RobustLocCLI(
        RobustLocModule,
        PoseDataModule,
        args=args,
        seed_everything_default=0,
        auto_configure_optimizers=False,
        save_config_kwargs={"overwrite": True},
    )


def main(args: list[str] | None = None) -> int:
    """The ``robustloc`` console script once a subcommand is named (:mod:`robustloc.training.cli`
    answers the rest); returns the exit status. A run stopped
    by SIGTERM or SIGUSR1 (after saving ``last.ckpt``) exits with 128 + the signal number."""
    argv = list(sys.argv[1:] if args is None else args)
    try:
        run_cli(argv)
    except SceneNotFoundError as exc:
        command = " ".join(["robustloc", *[a for a in argv if a in SUBCOMMANDS][:1]])
        print(f"{command}: error: {exc}; {prepare_hint(exc.scene, exc.root)}", file=sys.stderr,
              flush=True)
        return 2
    except SIGTERMException as exc:
        stopped_by = preempting_signal(exc)
        print(f"robustloc: preempted by {stopped_by.name}", file=sys.stderr, flush=True)
        return 128 + stopped_by
    return 0


if __name__ == "__main__":
    sys.exit(main())
