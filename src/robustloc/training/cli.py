"""The ``robustloc`` console script: ``robustloc fit|validate|test|predict [options]``.

A command line naming a subcommand goes to the Lightning CLI
(:mod:`robustloc.training.lightning_cli`), which builds its parser from the classes and so
imports Lightning and torch. ``robustloc``, ``robustloc --help`` and a bad option without a
subcommand are answered here, from the standard library alone, in well under a second.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]

SUBCOMMANDS = {
    "fit": "train the network (validating on the way); --ckpt_path resumes",
    "validate": "score a checkpoint (--ckpt_path) on the validation split",
    "test": "score a checkpoint (--ckpt_path) on the test sequences",
    "predict": "write a checkpoint's trajectories (TUM files) for the test sequences",
}
# Options of Lightning's top-level parser: a config file there may name the subcommand.
_LIGHTNING_TOP_LEVEL = ("-c", "--config", "--print_config")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="robustloc",
        description="Lightning CLI of robustloc: the same network and data classes as "
                    "robustloc-train, configured by their constructor arguments.",
        epilog="Each subcommand lists its own options: robustloc fit --help. "
               "robustloc fit --print_config prints a complete YAML to start from.")
    p.add_argument("-c", "--config", help="a YAML file of subcommand and options")
    p.add_argument("--print_config", nargs="?", const=True, metavar="[=flags]",
                   help="print the configuration after parsing and exit")
    sub = p.add_subparsers(dest="subcommand", metavar="{" + ",".join(SUBCOMMANDS) + "}",
                           required=True)
    for name, text in SUBCOMMANDS.items():
        sub.add_parser(name, help=text, add_help=False)
    return p


def _needs_lightning(argv: list[str]) -> bool:
    """Whether ``argv`` names a subcommand or a top-level option only Lightning can act on."""
    return any(a in SUBCOMMANDS or a.split("=", 1)[0] in _LIGHTNING_TOP_LEVEL
               or (a.startswith("-c") and not a.startswith("--")) for a in argv)


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``robustloc`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if args is None else args)
    if not _needs_lightning(argv):
        # Exits: 0 for --help, 2 with the usage line for anything else without a subcommand.
        _parser().parse_args(argv)
    from robustloc.training.lightning_cli import main as lightning_main

    return lightning_main(argv)


if __name__ == "__main__":
    sys.exit(main())
