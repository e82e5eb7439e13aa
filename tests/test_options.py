"""Shared command-line spellings: deprecated aliases, lists written either way, the argument set
of the commands that read checkpoints."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from robustloc.options import (
    ListAction,
    add_checkpoint_arguments,
    add_deprecated,
    named_checkpoints,
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cmd")
    p.add_argument("--out")
    add_deprecated(p, "--output", "--out", "out")
    p.add_argument("--n-frames", type=int, default=5)
    add_deprecated(p, "--frames", "--n-frames", "n_frames", type=int)
    p.add_argument("--severities", action=ListAction, type=int, default=[1, 2])
    p.add_argument("--sequences", action=ListAction)
    return p


def test_an_old_spelling_sets_the_new_option_with_a_one_line_notice(capsys):
    args = _parser().parse_args(["--output", "a.tum", "--frames", "7"])
    assert (args.out, args.n_frames) == ("a.tum", 7)
    assert capsys.readouterr().err.splitlines() == [
        "cmd: --output is deprecated, use --out (same meaning)",
        "cmd: --frames is deprecated, use --n-frames (same meaning)"]
    args = _parser().parse_args(["--out", "b.tum"])
    assert (args.out, args.n_frames) == ("b.tum", 5) and capsys.readouterr().err == ""
    assert "--output" not in _parser().format_help()


@pytest.mark.parametrize("argv", [["a", "b", "c"], ["a,b,c"], ["a,b", "c"]])
def test_a_list_is_the_same_space_or_comma_separated(argv):
    assert _parser().parse_args(["--sequences", *argv]).sequences == ["a", "b", "c"]


def test_list_items_are_converted_after_the_split(capsys):
    assert _parser().parse_args(["--severities", "1,3", "5"]).severities == [1, 3, 5]
    assert _parser().parse_args([]).severities == [1, 2]
    with pytest.raises(SystemExit) as info:
        _parser().parse_args(["--severities", "1,x"])
    assert info.value.code == 2 and "--severities" in capsys.readouterr().err


CHECKPOINT_OPTIONS = {"--checkpoint", "--config", "--name", "--root", "--scene", "--sequences",
                      "--device"}


def _checkpoint_options(parser: argparse.ArgumentParser) -> dict[str, tuple]:
    return {a.option_strings[0]: (type(a).__name__, a.help, a.required, a.default)
            for a in parser._actions if set(a.option_strings) & CHECKPOINT_OPTIONS}


def test_the_commands_that_read_checkpoints_take_one_argument_set():
    from robustloc.inference import robustness_cli, salience_cli, stream_cli

    several = _checkpoint_options(robustness_cli._parser())
    assert set(several) == CHECKPOINT_OPTIONS
    salience = _checkpoint_options(salience_cli._parser())
    # robustloc-robustness --combine reads earlier results instead of checkpoints, so there
    # --checkpoint alone is optional (main refuses neither or both in one line).
    kind, text, required, default = several["--checkpoint"]
    assert required is False
    assert salience.pop("--checkpoint") == (kind, text, True, default)
    assert salience == {k: v for k, v in several.items() if k != "--checkpoint"}
    single = _checkpoint_options(stream_cli._parser())
    assert set(single) == {"--checkpoint", "--config", "--device"}
    assert single["--device"] == several["--device"]


def test_each_checkpoint_is_named_and_paired_with_its_config():
    parser = argparse.ArgumentParser(prog="cmd")
    add_checkpoint_arguments(parser, several=True)
    two = ["--checkpoint", "runs/a/checkpoints/last.ckpt", "--checkpoint", "b.ckpt"]
    args = parser.parse_args([*two, "--config", "x.yaml", "--config", "y.yaml"])
    assert named_checkpoints(args) == [("a", Path("runs/a/checkpoints/last.ckpt"), "x.yaml"),
                                       ("b", Path("b.ckpt"), "y.yaml")]
    args = parser.parse_args([*two, "--name", "mine", "--name", "theirs"])
    assert [name for name, _, _ in named_checkpoints(args)] == ["mine", "theirs"]
    with pytest.raises(ValueError, match=r"^--name: give one per --checkpoint \(2\), got 1$"):
        named_checkpoints(parser.parse_args([*two, "--name", "mine"]))


def _command_parsers() -> dict[str, argparse.ArgumentParser]:
    """The commands' own parsers (each builds without importing torch)."""
    from robustloc.data.prepare import command, synthetic
    from robustloc.inference import robustness_cli, salience_cli, stream_cli

    return {"prepare": command.build_parser(), "synthetic": synthetic.build_parser(),
            "stream": stream_cli._parser(), "robustness": robustness_cli._parser(),
            "salience": salience_cli._parser()}


@pytest.mark.parametrize(("name", "head", "option"), [
    ("prepare", ["robotcar", "raw", "--scene", "s"], "--sequences"),
    ("prepare", ["4seasons", "raw", "--scene", "s"], "--recordings"),
    ("prepare", ["7scenes", "--raw", "raw"], "--scenes"),
    ("prepare", ["cambridge", "--raw", "raw"], "--scenes"),
    ("prepare", ["reference", "images", "poses", "--scene", "s"], "--sequences"),
    ("prepare", ["perturb"], "--sequences"),
    ("synthetic", [], "--sequences"),
    ("robustness", ["--checkpoint", "a.ckpt"], "--sequences"),
    ("salience", ["--checkpoint", "a.ckpt"], "--sequences")])
def test_every_command_s_lists_are_the_same_space_or_comma_separated(name, head, option):
    parser = _command_parsers()[name]
    dest = option.lstrip("-")
    spaced = parser.parse_args([*head, option, "a", "b", "c"])
    commas = parser.parse_args([*head, option, "a,b", "c"])
    assert getattr(spaced, dest) == getattr(commas, dest) == ["a", "b", "c"]


@pytest.mark.parametrize(("name", "head", "old", "new", "dest"), [
    ("stream", ["--checkpoint", "a.ckpt", "--input", "x"], "--output", "--out", "out"),
    ("prepare", ["robotcar", "raw", "--scene", "s"], "--out", "--root", "root"),
    ("prepare", ["perturb", "--sequences", "a"], "--out", "--root", "root"),
])
def test_a_command_s_old_spelling_still_works_and_says_so(name, head, old, new, dest, capsys):
    parser = _command_parsers()[name]
    assert getattr(parser.parse_args([*head, new, "x1"]), dest) == "x1"
    assert capsys.readouterr().err == ""
    assert getattr(parser.parse_args([*head, old, "x2"]), dest) == "x2"
    [notice] = capsys.readouterr().err.splitlines()
    assert notice.endswith(f": {old} is deprecated, use {new} (same meaning)")
