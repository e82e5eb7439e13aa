"""Start-up cost of every console script: ``<script> --help``, wall time and CPU time.

    python benchmarks/bench_startup.py [--scripts robustloc robustloc-stream] [--repeats 3] \\
        [--out outputs/startup.json] [--installed]

Runs each console script of ``pyproject.toml`` with ``--help`` ``--repeats`` times in a fresh
process (and ``robustloc fit --help``, which builds the Lightning parser), prints the median
wall-clock seconds and the median CPU seconds (user + system of the child, which a loaded machine
inflates far less than the wall time), and writes every sample to ``--out`` as JSON. By default
a script runs as its entry point of this checkout's ``pyproject.toml``
(``python -c "from <module> import main; main()"``, what the installed wrapper does), so that
the figures are those of the code here; ``--installed`` runs the installed wrappers instead. The
figures mean something only on a machine with nothing else running: the load average at the
start and end is recorded beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import tomllib

from robustloc.atomic import atomic_write

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
# Beyond each script's --help: the Lightning CLI's subcommand help, which needs Lightning.
EXTRA = {"robustloc fit": ("robustloc", ["fit", "--help"])}


def launcher(script: str, installed: bool) -> list[str]:
    """The command line that starts ``script``."""
    if installed:
        return [str(Path(sys.executable).with_name(script))]
    module, _, function = SCRIPTS[script].partition(":")
    return [sys.executable, "-c", f"import sys; from {module} import {function}; "
            f"sys.exit({function}())"]


def measure(command: list[str], repeats: int) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of each of ``repeats`` runs of ``command``."""
    walls, cpus = [], []
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO / "src"), *filter(None, [os.environ.get("PYTHONPATH")])])}
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True,
                       env=env)
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return walls, cpus


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    choices = sorted(SCRIPTS) + sorted(EXTRA)
    parser.add_argument("--scripts", nargs="+", default=choices, choices=choices)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="one run each (a smoke run)")
    parser.add_argument("--installed", action="store_true",
                        help="run the installed console scripts, not this checkout's entry points")
    parser.add_argument("--out", type=Path, default=Path("outputs/startup.json"),
                        help="JSON file of every sample (default: outputs/startup.json)")
    args = parser.parse_args(argv)
    if args.quick:
        args.repeats = 1
    start_load = os.getloadavg()
    print(f"load average at the start: {' '.join(f'{v:.2f}' for v in start_load)}")
    print(f"{'command':<24} {'wall (s)':>9} {'CPU (s)':>9}")
    commands = {}
    for name in args.scripts:
        script, extra = EXTRA.get(name, (name, ["--help"]))
        command = [*launcher(script, args.installed), *extra]
        walls, cpus = measure(command, args.repeats)
        commands[name] = {"argv": [script, *extra], "wall_s": walls, "cpu_s": cpus,
                          "wall_median_s": statistics.median(walls),
                          "cpu_median_s": statistics.median(cpus)}
        print(f"{name:<24} {statistics.median(walls):>9.2f} {statistics.median(cpus):>9.2f}",
              flush=True)
    end_load = os.getloadavg()
    print(f"load average at the end: {' '.join(f'{v:.2f}' for v in end_load)}")
    record = {"repeats": args.repeats, "installed": args.installed, "python": sys.version,
              "cpu_count": os.cpu_count(), "load_average_start": list(start_load),
              "load_average_end": list(end_load), "commands": commands}
    atomic_write(args.out, json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
