"""``cells.json``: every cell of the tables with its per-seed numbers and runs, read back.

At the scales that repeat runs over seeds the table writer
(:func:`robustloc.paper.render.write_tables`) saves, beside the tables, one entry per cell::

    {"row", "column", "paper", "metric", "sweep", "select", "test",
     "weights": "none" | "imagenet" | ... | null,     # the trunk's initial weights (model.weights)
     "seeds": {seed: [numbers]} | null, "missing": reason | null,
     "runs": {seed: {"host": {"cpu", "torch_threads", ...} | null,
                     "own": {metric: value} | null,      # the run's own test
                     "constant": {metric: value} | null}}}   # the image-blind constant there

and per table its comparisons (the texts, and every test with its p-values) and its runs that
learnt nothing. :class:`RecordedCells` reads such a file back as a source of numbers for the
table writer, so that tables can be written again (with another method, or with new cells from
sweeps beside them: :class:`Chained`) without the run folders.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from robustloc.paper.plan import seeds_of
from robustloc.paper.published import BenchCell, Cell, RunCell, Scale
from robustloc.paper.sweeps import Missing, RunInfo, format_seeds

#: Version of the file's layout (1: without ``weights`` and ``runs``).
FORMAT = 2


def _key(sweep: str, select: Mapping[str, str], test: str | None, metric: str) -> tuple:
    return sweep, tuple(sorted((str(k), str(v)) for k, v in select.items())), test, metric


def cell_key(cell: RunCell, scale: Scale) -> tuple:
    """The identity of ``cell`` at ``scale`` in a cells file: sweep, select, test, metric."""
    return _key(cell.sweep_at(scale), cell.select[scale], cell.test_at(scale), cell.metric)


def run_entry(info: RunInfo) -> dict:
    return {"host": dict(info.host) if info.host else None,
            "own": dict(info.own) if info.own else None,
            "constant": dict(info.constant) if info.constant else None}


class RecordedCells:
    """The cells of a ``cells.json`` as a source of numbers: the interface of
    :class:`robustloc.paper.sweeps.SweepResults` that the table writer uses."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        try:
            data = json.loads(self.path.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{self.path}: not a readable cells.json ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("tables"), dict):
            raise ValueError(f"{self.path}: expected a JSON object with 'scale' and 'tables'")
        self.scale: Scale = data.get("scale")  # type: ignore[assignment]
        self.notes: list[str] = [str(n) for n in data.get("notes") or []]
        self._cells: dict[tuple, dict] = {}
        for key, table in data["tables"].items():
            for i, entry in enumerate(table.get("cells") or []):
                try:
                    k = _key(entry["sweep"], entry["select"], entry.get("test"), entry["metric"])
                except (KeyError, TypeError, AttributeError):
                    raise ValueError(f"{self.path}: tables.{key}.cells[{i}] needs sweep, "
                                     "select and metric") from None
                if entry.get("seeds") or k not in self._cells:
                    self._cells[k] = entry

    def _entry(self, cell: RunCell) -> dict | None:
        return self._cells.get(cell_key(cell, self.scale))

    def seed_numbers(self, cell: RunCell) -> dict[str, tuple[float, ...]] | Missing:
        entry = self._entry(cell)
        if entry is None:
            return Missing(f"not in {self.path.name}")
        if not entry.get("seeds"):
            return Missing(str(entry.get("missing") or f"no seeds in {self.path.name}"))
        return {str(s): tuple(float(v) for v in values) for s, values in entry["seeds"].items()}

    def seed_runs(self, cell: RunCell) -> dict[str, RunInfo]:
        entry = self._entry(cell) or {}
        out = {}
        for seed, run in (entry.get("runs") or {}).items():
            run = run or {}
            out[str(seed)] = RunInfo(run.get("host"), entry.get("weights"), run.get("own"),
                                     run.get("constant"))
        for seed in entry.get("seeds") or {}:
            out.setdefault(str(seed), RunInfo(None, entry.get("weights")))
        return out

    def value(self, cell: Cell) -> str | Missing:
        if isinstance(cell, BenchCell):
            return Missing(f"benchmark not in {self.path.name}")
        got = self.seed_numbers(cell)
        if isinstance(got, Missing):
            return got
        return format_seeds(got, seeds_of(cell.sweep_at(self.scale), self.scale))

    def bench(self, sweep: str) -> dict | Missing:
        return Missing(f"benchmark not in {self.path.name}")


class Chained:
    """Several sources of numbers merged seed by seed, the first source that has a seed of a
    cell answering for it (new sweeps before a cells file of earlier runs): the seeds 3-4 that
    new sweeps ran join the seeds 0-2 that a cells file recorded. Where two sources both have a
    seed and its numbers differ (beyond float rounding), the first one's are used and
    :attr:`notes` says so; where they agree, :attr:`reproduced` counts it."""

    def __init__(self, sources: Sequence) -> None:
        if not sources:
            raise ValueError("Chained needs at least one source")
        scales = {s.scale for s in sources}
        if len(scales) > 1:
            raise ValueError(f"sources of different scales: {', '.join(sorted(scales))}")
        self.sources = list(sources)
        self.scale: Scale = self.sources[0].scale
        self._notes = [n for s in self.sources for n in getattr(s, "notes", [])]
        self._conflicts: dict[tuple, str] = {}
        self._reproduced: set[tuple] = set()
        self._merges: dict[tuple, tuple] = {}

    @property
    def notes(self) -> list[str]:
        return self._notes + self.conflicts

    @property
    def conflicts(self) -> list[str]:
        """One line per (cell, seed) whose numbers two sources disagree on."""
        return list(self._conflicts.values())

    @property
    def reproduced(self) -> int:
        """How many (cell, seed) pairs two sources both had, with the same numbers."""
        return len(self._reproduced)

    def _merged(self, cell: RunCell) -> tuple[dict[str, tuple[float, ...]], dict[str, RunInfo],
                                              Missing, list]:
        # A table asks for a cell's numbers, runs and value in turn: merge each cell once.
        key = cell_key(cell, self.scale)
        if key not in self._merges:
            self._merges[key] = self._merge(cell)
        return self._merges[key]

    def _merge(self, cell: RunCell) -> tuple[dict[str, tuple[float, ...]], dict[str, RunInfo],
                                             Missing, list]:
        numbers: dict[str, tuple[float, ...]] = {}
        runs: dict[str, RunInfo] = {}
        used: list = []
        first_missing: Missing | None = None
        for source in self.sources:
            got = source.seed_numbers(cell)
            if isinstance(got, Missing):
                first_missing = first_missing or got
                continue
            infos = source.seed_runs(cell)
            for seed, values in got.items():
                if seed not in numbers:
                    numbers[seed] = values
                    runs[seed] = infos.get(seed, RunInfo())
                    if source not in used:
                        used.append(source)
                    continue
                key = (cell_key(cell, self.scale), seed)
                same = len(values) == len(numbers[seed]) and all(
                    math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
                    for a, b in zip(values, numbers[seed], strict=True))
                if same:
                    self._reproduced.add(key)
                else:
                    self._conflicts[key] = (
                        f"{_describe(cell, self.scale)}, seed {seed}: "
                        f"{' / '.join(f'{v:.4g}' for v in numbers[seed])} used, another source "
                        f"recorded {' / '.join(f'{v:.4g}' for v in values)}")
        return numbers, runs, first_missing or Missing("no source has it"), used

    def seed_numbers(self, cell: RunCell) -> dict[str, tuple[float, ...]] | Missing:
        numbers, _, missing, _ = self._merged(cell)
        return numbers or missing

    def seed_runs(self, cell: RunCell) -> dict[str, RunInfo]:
        return self._merged(cell)[1]

    def value(self, cell: Cell) -> str | Missing:
        if isinstance(cell, BenchCell):
            values = [s.value(cell) for s in self.sources]
            return next((v for v in values if not isinstance(v, Missing)), values[0])
        numbers, _, missing, used = self._merged(cell)
        if not numbers:
            return missing
        if len(used) == 1:
            return used[0].value(cell)
        return format_seeds(dict(sorted(numbers.items(), key=lambda kv: _seed_order(kv[0]))),
                            seeds_of(cell.sweep_at(self.scale), self.scale))

    def bench(self, sweep: str) -> dict | Missing:
        first: Missing | None = None
        for source in self.sources:
            got = source.bench(sweep)
            if isinstance(got, dict):
                return got
            first = first or got
        return first  # type: ignore[return-value]


def _seed_order(seed: str) -> tuple:
    return (0, int(seed), "") if seed.isdigit() else (1, 0, seed)


def _describe(cell: RunCell, scale: Scale) -> str:
    select = ",".join(f"{k}={v}" for k, v in sorted(cell.select[scale].items()))
    test = f" on {cell.test_at(scale)}" if cell.test_at(scale) else ""
    return f"{cell.sweep_at(scale)} {select}{test} ({cell.metric})"
