"""The cumulative error curves beside a paper table: a panel per test set (a column group of the
table), a line per network (a row of ours), the seeds of a cell as a band.

Each line is drawn from the per-frame errors of its runs' test trajectories
(``<run>/trajectories/*.gt.tum`` and ``.pred.tum``; an extra test set's in
``trajectories/<name>/``), every test sequence of a run pooled. A table whose one row of ours
spans several columns (the frames table) gets one panel with a line per column instead.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from robustloc.curves import Curve
from robustloc.metrics import frame_errors
from robustloc.paper.plan import seeds_of
from robustloc.paper.published import PaperTable, RunCell
from robustloc.paper.sweeps import Missing, SweepResults
from robustloc.trajectory import read_trajectory_pairs

__all__ = ["run_frame_errors", "table_curves"]


def run_frame_errors(run_dir: Path, test: str | None = None
                     ) -> tuple[np.ndarray, np.ndarray] | None:
    """Per-frame translation (m) and rotation (deg) errors of every test frame of a run (of its
    extra test set ``test``), or None where it wrote no trajectories."""
    folder = Path(run_dir) / "trajectories" / (test or "")
    pairs = read_trajectory_pairs(folder)
    if not pairs:
        return None
    errors = [frame_errors(*(torch.from_numpy(p[k]) for k in ("pred_t", "pred_q", "gt_t",
                                                             "gt_q")))
              for p in pairs.values()]
    return (np.concatenate([t.numpy() for t, _ in errors]),
            np.concatenate([r.numpy() for _, r in errors]))


def _column_titles(table: PaperTable) -> list[str]:
    """The test set of each value column: its group where the table has groups, else its
    name."""
    if table.groups:
        return [g for g, n in table.groups for _ in range(n)]
    return list(table.columns)


def table_curves(table: PaperTable, results: SweepResults) -> dict[str, list[Curve]]:
    """``{panel: [Curve per line]}`` of ``table``'s finished runs under ``results`` (empty
    where none wrote trajectories); cells of one row and panel that name the same run (the mean
    and the median column) count once."""
    scale = results.scale
    titles = _column_titles(table)
    rows = [r for s in table.sections for r in s.rows
            if any(isinstance(c, RunCell) for c in r.ours or ())]
    by_column = len(rows) == 1
    # panel -> line -> {(run folder, extra test): None}, in table order.
    found: dict[str, dict[str, dict[tuple[Path, str | None], None]]] = {}
    for row in rows:
        label = row.ours_label or row.label
        for k, cell in enumerate(row.ours or ()):
            if not isinstance(cell, RunCell):
                continue
            panel, line = (label, titles[k]) if by_column else (titles[k], label)
            runs = found.setdefault(panel, {}).setdefault(line, {})
            for seed in seeds_of(cell.sweep_at(scale), scale) or (None,):
                run = results.find(cell, seed)
                if not isinstance(run, Missing) and run.status == "ok":
                    runs[(run.run_dir, cell.test_at(scale))] = None
    out: dict[str, list[Curve]] = {}
    for panel, lines in found.items():
        curves = []
        for line, runs in lines.items():
            errors = [e for e in (run_frame_errors(d, test) for d, test in runs) if e is not None]
            if errors:
                curves.append(Curve(line, [t for t, _ in errors], [r for _, r in errors]))
        if curves:
            out[panel] = curves
    return out
