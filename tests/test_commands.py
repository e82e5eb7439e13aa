"""Every console script as a user runs it: a subprocess, its exit status, and its start-up cost."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]


def console_command(name: str) -> list[str]:
    """The installed console script, or its module's ``main`` where it is not installed."""
    script = Path(sys.executable).with_name(name)
    if script.is_file():
        return [str(script)]
    module, _, function = SCRIPTS[name].partition(":")
    return [sys.executable, "-c", f"import sys; from {module} import {function}; "
            f"sys.exit({function}())"]


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_help_exits_0_and_a_bad_option_exits_2(name):
    done = subprocess.run([*console_command(name), "--help"], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "usage" in done.stdout.lower() or "powered by hydra" in done.stdout.lower()
    bad = subprocess.run([*console_command(name), "--no-such-option"], capture_output=True,
                         text=True, timeout=300)
    assert bad.returncode != 0
    assert "Traceback" not in bad.stderr


# Run in one interpreter: each script's --help, a bad option and (the Lightning CLI) no subcommand,
# with the modules each one newly imported. Heavy modules are imported once per process, so the
# first script that imports torch is the one named.
_PROBE = """
import contextlib, importlib, io, json, sys
scripts = json.loads(sys.argv[1])
report = []
for name, target in scripts.items():
    module, _, function = target.partition(":")
    before = set(sys.modules)
    calls = [["--help"], ["--no-such-option"]] + ([[]] if name == "robustloc" else [])
    codes = []
    for args in calls:
        sys.argv = [name, *args]
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            try:
                code = getattr(importlib.import_module(module), function)()
            except SystemExit as exc:
                code = exc.code
        codes.append(code)
    heavy = sorted(m for m in set(sys.modules) - before if m in ("torch", "lightning"))
    report.append([name, codes, heavy])
print(json.dumps(report))
"""


def test_help_and_bad_options_answer_before_torch_is_imported():
    """``--help`` and an argument error of every console script return without importing torch
    or Lightning (both cost tens of seconds on a loaded machine); the ``robustloc`` Lightning CLI
    answers its top-level ``--help`` and a missing subcommand the same way."""
    import json

    done = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(SCRIPTS)], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert {name for name, _, _ in report} == set(SCRIPTS)
    for name, codes, _ in report:
        assert codes[0] in (0, None), f"{name} --help exited {codes[0]}"
        assert codes[1] not in (0, None), f"{name} --no-such-option exited {codes[1]}"
        assert all(c not in (0, None) for c in codes[2:]), f"{name} without a subcommand: {codes}"
    assert [(name, heavy) for name, _, heavy in report if heavy] == []


def test_the_stream_window_choices_are_the_localizer_s():
    from robustloc.inference import stream_cli
    from robustloc.inference.streaming import WINDOWS

    [window] = [a for a in stream_cli._parser()._actions if a.dest == "window"]
    assert tuple(window.choices) == WINDOWS
