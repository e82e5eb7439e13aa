"""The README's commands as a user types them: the quick start and the table of commands.

Every command of both is parsed by the program it names (argparse commands up to the end of
their argument parsing, the Hydra apps by composing their config with the overrides), so that a
renamed option, config group or subcommand fails here; the slow test runs the quick start's own
lines from an empty folder, at a smaller frame count.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.test_commands import SCRIPTS, console_command

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
HYDRA_APPS = {"robustloc-train", "robustloc-eval", "robustloc-retrieval"}
#: Placeholders of the README's table, as a user would fill them in.
PLACEHOLDERS = {"<download>": "raw", "<prepared>": "prepared", "=...": "=x.ckpt"}


def _section(title: str) -> str:
    start = README.index(f"## {title}\n")
    end = README.find("\n## ", start + 1)
    return README[start:end if end > 0 else None]


def quick_start() -> list[str]:
    """The quick start's command lines, comments dropped."""
    section = _section("Quick start")
    block = section[section.index("```bash\n") + 8:]
    block = block[:block.index("```")]
    return [line.split(" #")[0].strip() for line in block.splitlines() if line.strip()]


def _expand(command: str) -> list[str]:
    """``a b\\|c d`` -> ``["a b d", "a c d"]``: each alternative of a table cell is a command."""
    words = command.replace("\\|", "|").split()
    out = [[]]
    for word in words:
        if "|" in word and not word.startswith("hydra/launcher"):
            out = [[*o, alt] for o in out for alt in word.split("|")]
        else:
            out = [[*o, word] for o in out]
    return [" ".join(o) for o in out]


def table_commands() -> list[str]:
    """Every command of the "What is in it" table (its second column), alternatives expanded."""
    commands = []
    for line in _section("What is in it").splitlines()[4:]:
        if not line.startswith("|"):
            continue
        cell = re.split(r"(?<!\\)\|", line)[2]
        for span in re.findall(r"`([^`]+)`", cell):
            for word, value in PLACEHOLDERS.items():
                span = span.replace(word, value)
            if span.startswith("hydra/"):  # the launchers of the sweep before it
                commands[-1] += " " + span.replace("\\|", "|")
            else:
                commands += _expand(span.strip())
    return commands


class _Parsed(Exception):
    def __init__(self, namespace: argparse.Namespace) -> None:
        self.namespace = namespace


def _parse_only(monkeypatch, argv: list[str]) -> argparse.Namespace:
    """Run the command's entry point on ``argv`` up to the end of its argument parsing."""
    original = argparse.ArgumentParser.parse_args

    def parse_then_stop(self, args=None, namespace=None):
        raise _Parsed(original(self, args, namespace))

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)
    program, *args = argv
    if program == "python":
        assert args[0] == "-m", argv
        module, function, args = args[1], "main", args[2:]
    else:
        module, _, function = SCRIPTS[program].partition(":")
    main = getattr(__import__(module, fromlist=[function]), function)
    if "..." in args:  # "more arguments": the subcommand at least must exist
        with pytest.raises(SystemExit) as stopped:
            main([a for a in args if a != "..."] + ["--help"])
        assert stopped.value.code == 0, argv
        return argparse.Namespace()
    with pytest.raises(_Parsed) as parsed:
        main(args)
    return parsed.value.namespace


def _compose(argv: list[str]) -> None:
    from hydra import compose, initialize_config_dir

    from robustloc.training.configs import CONFIG_DIR

    program, *overrides = argv
    jobs = [[]]
    for override in overrides:
        key, _, value = override.partition("=")
        if "-m" in overrides and "," in value and "[" not in value:  # a sweep: one job a value
            jobs = [[*job, f"{key}={v}"] for job in jobs for v in value.split(",")]
        elif override != "-m":
            jobs = [[*job, override] for job in jobs]
    name = "retrieval" if program == "robustloc-retrieval" else "config"
    launcher = any(o.startswith("hydra/") for o in overrides)
    for job in jobs:
        with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
            cfg = compose(name, overrides=job, return_hydra_config=launcher)
        assert cfg.model._target_


def _check(command: str, monkeypatch) -> None:
    env, argv = {}, shlex.split(command)
    while argv and re.fullmatch(r"[A-Z_]+=\S*", argv[0]):
        key, _, value = argv.pop(0).partition("=")
        env[key] = value
    program = argv[0]
    if program == "make":
        makefile = (REPO / "Makefile").read_text()
        assert re.search(rf"^{re.escape(argv[1])}:", makefile, re.M), command
    elif program == "source":
        assert argv[1] == ".venv/bin/activate" and "VENV ?= .venv" in (
            REPO / "Makefile").read_text()
    elif program in HYDRA_APPS:
        for alternative in _expand_launchers(argv):
            _compose(alternative)
    elif program == "robustloc":
        from robustloc.training.lightning_cli import RobustLocCLI

        assert argv[1] in RobustLocCLI.subcommands(), command
    else:
        _parse_only(monkeypatch, argv)


def _expand_launchers(argv: list[str]) -> list[list[str]]:
    """``(hydra/launcher=joblib|submitit_slurm)`` -> one argv per launcher (and one without)."""
    base = [a for a in argv if not a.strip("()").startswith("hydra/launcher=")]
    chosen = [a.strip("()") for a in argv if a.strip("()").startswith("hydra/launcher=")]
    out = [base]
    for word in chosen:
        key, _, values = word.partition("=")
        out += [[*base, f"{key}={v}"] for v in values.split("|")]
    return out


def test_the_readme_lists_the_commands_this_test_reads():
    assert quick_start()[3].startswith("robustloc-prepare synthetic")
    programs = {shlex.split(c)[0] for c in table_commands()}
    assert programs >= {"robustloc-prepare", "robustloc-train", "robustloc-eval", "robustloc",
                        "robustloc-stream", "robustloc-convert", "robustloc-robustness",
                        "robustloc-salience", "make", "python"}


@pytest.mark.parametrize("command", quick_start() + table_commands())
def test_every_readme_command_parses_as_written(command, monkeypatch):
    _check(command, monkeypatch)


def _blocks(section: str, language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", _section(section), re.S)


def _write_drive(folder: Path, index: int, meta_json: str, frames: int = 40) -> None:
    """A drive as the worked example describes it: PNGs of ``meta.json``'s size named by their
    timestamps (microseconds, 10 Hz), ``poses.txt`` lines of the README's format, 10 m/s."""
    from PIL import Image

    meta = json.loads(meta_json)
    height, width = meta["image_size"]
    stamps = 1_500_000_000_000_000 + index * 10**9 + 100_000 * np.arange(frames)
    (folder / "images").mkdir(parents=True)
    lines = []
    for k, stamp in enumerate(stamps):
        shade = np.full((height, width, 3), (40 + 5 * k + 30 * index) % 256, dtype=np.uint8)
        Image.fromarray(shade).save(folder / "images" / f"{stamp}.png")
        yaw = 0.01 * k + 0.1 * index
        rotation = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
        t = [1.0 * k, 2.0 * index, 0.0]
        values = [v for row, tv in zip(rotation, t, strict=True) for v in (*row, tv)]
        lines.append(" ".join([str(stamp), *(f"{v:.17g}" for v in values)]))
    (folder / "poses.txt").write_text("\n".join(lines) + "\n")
    (folder / "meta.json").write_text(meta_json)


def test_the_bring_your_own_data_example_works_as_written(tmp_path, monkeypatch, capsys):
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    from robustloc.data.prepare.check import main_check
    from robustloc.training.configs import CONFIG_DIR

    [meta_json] = _blocks("Bring your own data", "json")
    [config] = _blocks("Bring your own data", "yaml")
    [commands] = _blocks("Bring your own data", "bash")
    for index, drive in enumerate(("drive_1", "drive_2", "drive_3")):
        _write_drive(tmp_path / "data" / "my_city" / drive, index, meta_json)
    (tmp_path / "my_configs" / "data").mkdir(parents=True)
    (tmp_path / "my_configs" / "data" / "my_city.yaml").write_text(config)
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DATA_ROOT", raising=False)
    lines = [line.split(" #")[0].split() for line in commands.splitlines() if line.strip()]
    assert lines[0][:2] == ["robustloc-prepare", "check"]
    assert main_check(lines[0][lines[0].index("--root") + 1]) == 0, capsys.readouterr().out
    for argv in lines[1:]:
        assert argv[:3] == ["robustloc-train", "--config-dir", "my_configs"], argv
        search = f"hydra.searchpath=[file://{tmp_path / argv[2]}]"
        with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
            cfg = compose("config", overrides=[search, *argv[3:]])
        data = instantiate(cfg.data, _convert_="all")
        data.setup("fit")
        data.train_dataloader()  # enough training windows for a batch
        assert data.test_sequences == ["drive_3"] and len(data.test_dataset) == 40


@pytest.mark.slow
def test_the_quick_start_runs_from_an_empty_folder(tmp_path):
    """The quick start after ``make``'s lines, in an empty folder, with 40 frames a traversal
    instead of 200 (enough for the smoke runs' windows)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "src"),
                                                      env.get("PYTHONPATH")]))
    for line in quick_start()[3:]:
        argv = shlex.split(line.replace("--max-frames 200", "--max-frames 40"))
        argv = [*console_command(argv[0]), *argv[1:]]
        if line.startswith("robustloc-prepare"):
            argv.append("--no-progress")
        done = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True,
                              timeout=1800)
        assert done.returncode == 0, (line, done.stdout[-3000:], done.stderr[-3000:])
        if line.startswith("robustloc-train -m"):
            assert done.stdout.count(" ok ") >= 3, done.stdout[-3000:]
        elif line.startswith("robustloc-train"):
            assert "Test errors on " in done.stdout and "results:" in done.stdout
