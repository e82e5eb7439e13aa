"""The runs each sweep of the paper's tables holds, derived from the tables
(:mod:`robustloc.paper.published`): the cells a sweep runs, the seeds each runs with, the
override keys that identify one of its runs, every sweep's name."""

from __future__ import annotations

from robustloc.paper.published import (
    SCALES,
    SEEDS,
    SWEEP_SEEDS,
    TABLES,
    RunCell,
    Scale,
)

__all__ = ["seeds_of", "sweep_cells", "sweep_keys", "sweep_names", "sweep_runs"]


def seeds_of(sweep: str, scale: Scale) -> tuple[str, ...]:
    """The seeds each cell of ``sweep`` runs with at ``scale`` (none: one run, default seed)."""
    if sweep in SWEEP_SEEDS:
        return SWEEP_SEEDS[sweep].get(scale, ())
    return SEEDS[scale]


def sweep_keys(sweep: str, scale: Scale) -> frozenset[str]:
    """The override keys that identify a run of ``sweep`` (all keys its cells select on, and
    ``seed`` where runs repeat)."""
    return frozenset(
        k
        for t in TABLES.values()
        for c in t.cells_at(scale)
        if isinstance(c, RunCell) and c.sweep_at(scale) == sweep
        for k in c.select[scale]
    ) | ({"seed"} if seeds_of(sweep, scale) else set())


def sweep_cells(sweep: str, scale: Scale) -> list[dict[str, str]]:
    """The distinct runs (their identifying overrides) that the tables read from ``sweep``."""
    seen: list[dict[str, str]] = []
    for t in TABLES.values():
        for c in t.cells_at(scale):
            if (isinstance(c, RunCell) and c.sweep_at(scale) == sweep
                    and dict(c.select[scale]) not in seen):
                seen.append(dict(c.select[scale]))
    return seen


def sweep_runs(sweep: str, scale: Scale) -> list[dict[str, str]]:
    """The runs of ``sweep`` at ``scale``: each cell of :func:`sweep_cells` once per seed of
    :func:`seeds_of` (with ``seed`` among its overrides), or once where runs do not repeat."""
    seeds = seeds_of(sweep, scale)
    cells = sweep_cells(sweep, scale)
    return [{**c, "seed": s} for c in cells for s in seeds] if seeds else cells


def sweep_names() -> list[str]:
    """Every sweep the tables read (at any scale), in table order."""
    names: list[str] = []
    for t in TABLES.values():
        for scale in SCALES:
            for c in t.cells_at(scale):
                name = c.sweep_at(scale) if isinstance(c, RunCell) else c.sweep
                if name not in names:
                    names.append(name)
    return names


