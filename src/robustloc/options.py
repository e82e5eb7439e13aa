"""Command-line spellings shared by the commands: one name per concept, lists written either way.

The commands name a concept alike (``--out`` for what they write, ``--sweeps`` for a folder of
sweeps, ``--n-frames`` for the window, ``--checkpoint`` for a robustloc ``.ckpt``); an older
spelling stays accepted with a one-line notice (:func:`add_deprecated`). A list option takes its
items space- or comma-separated, ``--sequences a b`` or ``--sequences a,b`` (:class:`ListAction`).
The commands that read checkpoints share one argument set (:func:`add_checkpoint_arguments`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["ListAction", "add_checkpoint_arguments", "add_deprecated", "model_name",
           "named_checkpoints", "positive_int"]


class _Deprecated(argparse.Action):
    """An old spelling of an option: stores into the new option's ``dest`` and says so once."""

    def __init__(self, option_strings: Sequence[str], dest: str, new: str = "",
                 **kwargs: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        print(f"{parser.prog}: {option_string} is deprecated, use {self.new} (same meaning)",
              file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_deprecated(parser: argparse.ArgumentParser, old: str, new: str, dest: str,
                   **kwargs: Any) -> None:
    """Accept ``old`` as an alias of the option ``new`` (whose value is ``dest``), hidden from
    ``--help``, with a one-line deprecation notice on stderr when used."""
    parser.add_argument(old, dest=dest, action=_Deprecated, new=new, help=argparse.SUPPRESS,
                        **kwargs)


class ListAction(argparse.Action):
    """A list option (``nargs="+"``) whose items may also be comma-separated; ``type`` converts
    each item after the split."""

    def __init__(self, option_strings: Sequence[str], dest: str,
                 type: Callable[[str], Any] | None = None, **kwargs: Any) -> None:  # noqa: A002
        self.item_type = type or str
        kwargs.setdefault("nargs", "+")
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        items = [v for value in values for v in str(value).split(",") if v]
        try:
            setattr(namespace, self.dest, [self.item_type(v) for v in items])
        except ValueError as exc:
            parser.error(f"{option_string}: {exc}")


def positive_int(text: str) -> int:
    """An argparse ``type``: an integer of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a positive integer expected, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"a positive integer expected, got {value}")
    return value


def add_checkpoint_arguments(parser: argparse.ArgumentParser, *, several: bool = False,
                             test_data: bool = False, required: bool = True) -> None:
    """The arguments of a command that reads robustloc checkpoints: ``--checkpoint`` and its
    ``--config`` (repeated, each with a ``--name``, when ``several``); with ``test_data`` the
    prepared test data in place of the checkpoint's (``--root``, ``--scene``, ``--sequences``);
    and ``--device`` (``None`` when not given: the command picks cuda where available, else
    cpu); ``required=False`` for a command that has another mode (it checks for itself)."""
    if several:
        parser.add_argument("--checkpoint", action="append", required=required,
                            help="a .ckpt written by robustloc (repeat for several models)")
        parser.add_argument("--config", action="append",
                            help="a network config per --checkpoint, in order, instead of the "
                            "one it records")
        parser.add_argument("--name", action="append",
                            help="a label per --checkpoint (default: the run folder's name)")
    else:
        parser.add_argument("--checkpoint", required=required,
                            help="a .ckpt written by robustloc")
        parser.add_argument("--config", help="a config of the network instead of the one the "
                            "checkpoint records (a run's config.yaml, or RobustLoc arguments)")
    if test_data:
        parser.add_argument("--root", help="prepared data root (default: the checkpoint's)")
        parser.add_argument("--scene", help="prepared scene (default: the checkpoint's)")
        parser.add_argument("--sequences", action=ListAction,
                            help="test sequences, space- or comma-separated (default: the "
                            "checkpoint's)")
    parser.add_argument("--device", help="torch device (default: cuda when available, else cpu)")


def model_name(checkpoint: Path) -> str:
    """The run folder's name (the folder above ``checkpoints/``), else the checkpoint's stem."""
    checkpoint = checkpoint.resolve()
    parent = checkpoint.parent
    return parent.parent.name if parent.name == "checkpoints" else checkpoint.stem


def named_checkpoints(args: argparse.Namespace) -> list[tuple[str, Path, str | None]]:
    """``(name, checkpoint, config)`` per ``--checkpoint`` of
    :func:`add_checkpoint_arguments` ``(several=True)``; names default to :func:`model_name`.
    ``ValueError`` where ``--config`` or ``--name`` are not one per ``--checkpoint``."""
    checkpoints = [Path(c) for c in args.checkpoint]
    for flag, values in (("--config", args.config), ("--name", args.name)):
        if values and len(values) != len(checkpoints):
            raise ValueError(f"{flag}: give one per --checkpoint ({len(checkpoints)}), got "
                             f"{len(values)}")
    names = args.name or [model_name(c) for c in checkpoints]
    configs = args.config or [None] * len(checkpoints)
    return list(zip(names, checkpoints, configs, strict=True))
