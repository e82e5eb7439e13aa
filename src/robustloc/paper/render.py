"""Filling a paper table with our numbers and writing it as Markdown and LaTeX.

A cell without a finished run is written as ``n/a [k]`` with the reason in note ``[k]``; the rest
of the table is still written. At scales that repeat runs over seeds (``cpu``) a cell is ``mean ±
std`` over the seeds, each table is followed by the runs that learnt nothing and the paired
differences of its comparisons, corrected for multiple comparisons (:mod:`robustloc.paper
.compare`), and ``cells.json`` holds every cell's per-seed values and runs
(:mod:`robustloc.paper.cells`).

Seeded numbers are one host's and one thread count's: a cell whose seeds ran on different hosts
(CPU model, torch threads) or a table whose cells did is refused (:class:`MixedRuns`), unless the
caller allows it (``allow_mixed_hosts``), and then the table says so; a cell whose seeds started
from different trunk weights is always refused.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from robustloc.atomic import atomic_write
from robustloc.curves import write_error_curves
from robustloc.paper.cells import FORMAT, run_entry
from robustloc.paper.compare import (
    ALPHA,
    LEARNT_NOTHING_FRACTION,
    Paired,
    correct,
    learnt_nothing,
    paired,
)
from robustloc.paper.curves import table_curves
from robustloc.paper.plan import seeds_of
from robustloc.paper.published import (
    METRIC_KEYS,
    OURS_LABEL,
    SCENE_TITLES,
    SCENES,
    SEEDS,
    SWEEP_SCENES,
    TABLES,
    BenchCell,
    Cell,
    PaperTable,
    Row,
    RunCell,
    Scale,
)
from robustloc.paper.sweeps import (
    Missing,
    RunInfo,
    SweepResults,
    describe_host,
    format_seeds,
)


class MixedRuns(ValueError):
    """A cell or table whose runs come from different hosts, thread counts or trunk weights."""


@dataclass
class Block:
    """A filled section: its rows as strings (stub first), a spanning group label, a heading."""

    rows: list[list[str]]
    group: str = ""
    heading: str = ""


@dataclass
class FilledTable:
    """A paper table with our numbers in: what the Markdown and LaTeX writers render.

    ``header``: the column header rows as ``(text, span)``, spans covering the value columns;
    ``flat_header``: one name per value column (Markdown); ``blocks``: the body; ``notes``: the
    numbered reasons (``notes[k-1]`` is ``[k]``) and ``remarks``: unnumbered notes.
    """

    table: PaperTable
    scale: Scale
    header: list[list[tuple[str, int]]]
    flat_header: list[str]
    blocks: list[Block]
    notes: list[str] = field(default_factory=list)
    remarks: list[str] = field(default_factory=list)
    #: Paired differences over seeds: (comparison label, one text per value column).
    comparisons: list[tuple[str, list[str]]] = field(default_factory=list)
    #: Every test behind :attr:`comparisons`: (comparison label, column, metric key, Paired).
    tests: list[tuple[str, str, str, Paired]] = field(default_factory=list)
    #: Runs that learnt nothing, per row: (row label, rate text, one text per value column: the
    #: cell without those runs, blank where none of its runs is one).
    learnt: list[tuple[str, str, list[str]]] = field(default_factory=list)

    @property
    def has_group_column(self) -> bool:
        return any(b.group for b in self.blocks)

    @property
    def missing(self) -> int:
        return sum(cell.startswith(MISSING) for b in self.blocks for r in b.rows for cell in r[1:])

    @property
    def filled(self) -> int:
        return len(self.table.cells_at(self.scale)) - self.missing


MISSING = "n/a"
SMOKE_WARNING = ("Synthetic smoke-scale numbers, not a reproduction: the 'this code' numbers "
                  "come from tiny models trained for a few steps on synthetic stand-in scenes. "
                  "They show that the sweep machinery runs end to end and are not comparable with "
                  "the paper's numbers.")
CPU_WARNING = ("CPU evidence scale, not a reproduction: the 'this code' numbers come from small "
               "networks (ResNet18, 64 px; each table says where its trunk started) trained for "
               "a fixed few hundred steps on procedural synthetic stand-in scenes, as mean ± "
               "std over seeds. They test whether the paper's orderings hold in miniature (see "
               "the paired differences); their magnitudes are not comparable with the paper's.")
#: The banner of each scale whose numbers are not the paper's experiment.
SCALE_WARNINGS: dict[str, str] = {"smoke": SMOKE_WARNING, "cpu": CPU_WARNING}


def _ours_label(row: Row, scale: Scale) -> str:
    label = row.ours_label or OURS_LABEL
    return f"{label} [{scale}]" if scale in SCALE_WARNINGS else label


def fill(table: PaperTable, results: SweepResults, allow_mixed_hosts: bool = False
         ) -> FilledTable:
    """Put our numbers (or ``n/a [k]``) into ``table``'s layout. ``results``: a
    :class:`SweepResults` or any source with its interface (:mod:`robustloc.paper.cells`).
    Raises :class:`MixedRuns` (one line) for a cell or table of runs from different hosts or
    thread counts unless ``allow_mixed_hosts``, and for a cell of runs from different trunk
    weights."""
    notes: list[str] = []
    scale = results.scale
    hosts, trunks = _check_runs(table, results, allow_mixed_hosts)

    def render(cell: Cell | None) -> str:
        if cell is None or (isinstance(cell, RunCell) and not cell.at(scale)):
            return ""
        value = results.value(cell)
        if isinstance(value, str):
            return value
        if value.reason not in notes:
            notes.append(value.reason)
        return f"{MISSING} [{notes.index(value.reason) + 1}]"

    ours_name = f"this code [{scale}]" if scale in SCALE_WARNINGS else "this code"
    if table.ours_as == "only":
        header = [[(c, 1) for c in table.columns]]
        flat = list(table.columns)
    elif table.ours_as == "column":
        header = [
            [(c, 2) for c in table.columns],
            [(label, 1) for _ in table.columns for label in ("paper", ours_name)],
        ]
        flat = [f"{c} ({label})" for c in table.columns for label in ("paper", ours_name)]
    else:
        header = ([list(table.groups)] if table.groups else []) + [[(c, 1) for c in table.columns]]
        spans = [g for g, n in table.groups for _ in range(n)] or [""] * len(table.columns)
        flat = [f"{g} {c}".strip() for g, c in zip(spans, table.columns, strict=True)]

    blocks = []
    for section in table.sections:
        rows: list[list[str]] = []
        for row in section.rows:
            ours = row.ours or (None,) * len(row.paper)
            if table.ours_as == "only":
                rows.append([row.label, *(render(o) for o in ours)])
            elif table.ours_as == "column":
                rows.append([row.label] + [v for p, o in zip(row.paper, ours, strict=True)
                                           for v in (p, render(o))])
            else:
                rows.append([row.label, *row.paper])
                if row.ours is not None:
                    rows.append([_ours_label(row, scale), *(render(o) for o in ours)])
        blocks.append(Block(rows, section.group, section.heading))

    remarks = list(table.notes)
    for sweep in dict.fromkeys(c.sweep for c in table.cells if isinstance(c, BenchCell)):
        bench = results.bench(sweep)
        if isinstance(bench, dict):
            device = bench.get("device", "an unnamed device")
            command = bench.get("command", "command not recorded")
            remarks.append("Speed of this code: iterations (one window, batch 1) per second of "
                           f"benchmarks/bench_network.py on {device} ({command}).")
    if scale in SCALE_WARNINGS:
        remarks.insert(0, SCALE_WARNINGS[scale])
        remarks.append(_standin_remark(table, scale))
    if len(hosts) > 1:
        remarks.append(_mixed_remark(hosts))
    elif len(hosts) == 1 and None not in hosts:
        remarks.append(f"Every run of this table: {describe_host(next(iter(hosts)))}.")
    trunk_remark = _trunk_remark(trunks)
    if trunk_remark:
        remarks.append(trunk_remark)
    filled = FilledTable(table, scale, header, flat, blocks, notes, remarks)
    if any(seeds_of(c.sweep_at(scale), scale) for c in table.cells_at(scale)
           if isinstance(c, RunCell)):
        filled.learnt = _learnt_nothing(table, results, len(_value_columns(table, flat)))
        filled.comparisons, filled.tests = _comparisons(table, results, flat)
        remarks += _method_remarks(filled)
        remarks += _seed_remarks(table, results)
    return filled


#: What each ``model.weights`` means to a reader of a table.
TRUNK_WEIGHTS = {
    "none": "random weights (trunk=scratch)",
    "synthetic": "the trunk robustloc-pretrain trained for semantic segmentation on procedural "
                 "towns that no test scene uses, stem and first stage frozen (trunk=synthetic)",
    "imagenet": "torchvision's ImageNet weights (trunk=imagenet)",
}


def _trunk_remark(trunks: Mapping[str, list[str]]) -> str | None:
    """Where the trunks of a table's runs started (``{weights: rows}``, rows named where they
    differ); None where no run records it."""
    if not trunks:
        return None
    if len(trunks) == 1:
        return f"Every trunk started from {_weights_text(next(iter(trunks)))}."
    return "Trunks started from " + "; ".join(
        f"{_weights_text(w)}: {', '.join(rows)}" for w, rows in sorted(trunks.items())) + "."


def _weights_text(weights: str) -> str:
    return TRUNK_WEIGHTS.get(weights, f"the weights file {weights}")


def _value_columns(table: PaperTable, flat: Sequence[str]) -> list[str]:
    """One name per cell of a row's ``ours``: the flat header of a row table, else the
    table's columns."""
    return list(flat) if table.ours_as == "row" else list(table.columns)


def _row_cells(table: PaperTable, scale: Scale) -> list[tuple[Row, list[RunCell]]]:
    return [(row, [c for c in row.ours or () if isinstance(c, RunCell) and c.at(scale)])
            for section in table.sections for row in section.rows if row.ours]


def _check_runs(table: PaperTable, results: SweepResults, allow_mixed_hosts: bool
                ) -> tuple[dict[tuple[str, int] | None, list[str]], dict[str, list[str]]]:
    """The hosts of the table's runs, each with the rows (and seeds) that ran there, and the
    trunk weights they started from, each with its rows; raises :class:`MixedRuns` as
    :func:`fill` says."""
    scale = results.scale
    hosts: dict[tuple[str, int] | None, list[str]] = {}
    trunks: dict[str, list[str]] = {}
    for row, cells in _row_cells(table, scale):
        for cell in cells:
            runs = results.seed_runs(cell)
            where = f"table {table.key}, {row.label!r} ({cell.sweep_at(scale)} " \
                    f"{_describe(cell.select[scale])})"
            weights = {info.weights for info in runs.values()}
            if len(weights) > 1:
                raise MixedRuns(f"{where}: seeds start from different trunk weights "
                                f"({', '.join(sorted(map(str, weights)))})")
            for w in weights - {None}:
                if row.label not in trunks.setdefault(w, []):
                    trunks[w].append(row.label)
            keys: dict[tuple[str, int] | None, list[str]] = {}
            for seed, info in runs.items():
                keys.setdefault(info.host_key(), []).append(seed)
            if len(keys) > 1 and not allow_mixed_hosts:
                raise MixedRuns(f"{where}: seeds from different hosts: " + "; ".join(
                    f"{describe_host(k)} (seeds {', '.join(v)})" for k, v in keys.items())
                    + " (allow_mixed_hosts / --allow-mixed-hosts to write it anyway)")
            for key, seeds in keys.items():
                entry = f"{row.label} (seeds {', '.join(seeds)})" if len(keys) > 1 \
                    else row.label
                if entry not in hosts.setdefault(key, []):
                    hosts[key].append(entry)
    if len(hosts) > 1 and not allow_mixed_hosts:
        raise MixedRuns(f"table {table.key}: runs from different hosts: " + "; ".join(
            f"{describe_host(k)} ({', '.join(v[:3])}{', ...' if len(v) > 3 else ''})"
            for k, v in hosts.items()) + " (allow_mixed_hosts / --allow-mixed-hosts to write "
            "it anyway)")
    return hosts, trunks


def _mixed_remark(hosts: Mapping[tuple[str, int] | None, list[str]]) -> str:
    return ("Mixed hosts (written with --allow-mixed-hosts): seeded numbers differ between CPU "
            "models and between thread counts, so rows of different hosts are different draws "
            "and their paired differences mix that in. " + "; ".join(
                f"{describe_host(k)}: {', '.join(v)}" for k, v in hosts.items()) + ".")


def _describe(select: Mapping[str, str]) -> str:
    return " ".join(f"{k}={v}" for k, v in sorted(select.items())) or "(defaults)"


def _learnt_nothing(table: PaperTable, results: SweepResults, width: int
                    ) -> list[tuple[str, str, list[str]]]:
    """Per row with seeds: how many of its runs learnt nothing
    (:func:`robustloc.paper.compare.learnt_nothing`) and each cell without them."""
    scale = results.scale
    out = []
    for row, _ in _row_cells(table, scale):
        judged: dict[tuple, bool | None] = {}
        failed_seeds: dict[int, set[str]] = {}
        for k, cell in enumerate(row.ours or ()):
            if not isinstance(cell, RunCell) or not cell.at(scale):
                continue
            for seed, info in results.seed_runs(cell).items():
                run = (cell.sweep_at(scale), _describe(cell.select[scale]), seed)
                verdict = learnt_nothing(info.own, info.constant)
                judged[run] = verdict if judged.get(run) is None else judged[run]
                if verdict:
                    failed_seeds.setdefault(k, set()).add(seed)
        if not judged:
            continue
        known = [v for v in judged.values() if v is not None]
        rate = f"{sum(known)} of {len(known)} runs" if known else "not judged"
        unknown = len(judged) - len(known)
        if unknown:
            rate += f" ({unknown} run{'s' if unknown > 1 else ''} without a recorded own test " \
                    "or constant)"
        texts = [""] * width
        for k, seeds in failed_seeds.items():
            cell = row.ours[k]  # type: ignore[index]
            got = results.seed_numbers(cell)
            if isinstance(got, Missing):
                continue
            kept = {s: v for s, v in got.items() if s not in seeds}
            wanted = seeds_of(cell.sweep_at(scale), scale)
            texts[k] = format_seeds(kept, wanted) if kept else "none left"
        out.append((row.label, rate, texts))
    return out


def comparison_pairs(table: PaperTable) -> list[tuple[Row, Row]]:
    """The comparisons of ``table``, as (row, reference) pairs with our cells: RobustLoc's row
    against each other row of a comparison table (difference RobustLoc - baseline), each row
    against the row above it in a section of an ablation table, then the table's own
    ``pairs``."""
    rows = [(s, r) for s in table.sections for r in s.rows if r.ours]
    by_label = {r.label: r for _, r in rows}
    pairs: list[tuple[Row, Row]] = []
    if table.key == "frames" or table.ours_as == "only":
        pass
    elif table.ours_as == "row":
        ours = [r for _, r in rows if (r.ours_label or OURS_LABEL) == OURS_LABEL]
        pairs = [(ours[0], r) for _, r in rows if r is not ours[0]] if ours else []
    else:
        for section in table.sections:
            members = [r for r in section.rows if r.ours]
            pairs += list(zip(members[1:], members[:-1], strict=True))
    for row, reference in table.pairs:
        pair = (by_label[row], by_label[reference])
        if pair not in pairs:
            pairs.append(pair)
    return pairs


def _comparisons(table: PaperTable, results: SweepResults, flat: Sequence[str]
                 ) -> tuple[list[tuple[str, list[str]]], list[tuple[str, str, str, Paired]]]:
    """The texts of every comparison per column, and every test behind them, corrected
    together: Holm within the declared primary family, Benjamini-Hochberg over all."""
    columns = _value_columns(table, flat)
    primary = {(row, ref, column) for row, ref, cols in table.primary for column in cols}
    texts: list[tuple[str, list[str | list[int]]]] = []
    tests: list[tuple[str, str, str, Paired]] = []
    flags: list[bool] = []
    for row, reference in comparison_pairs(table):
        label = f"{row.label} − {reference.label}"
        cells: list[str | list[int]] = []
        for k, cell, _, a, b in _seed_pairs(row, reference, results):
            if isinstance(cell, str):
                cells.append(cell)
                continue
            diffs = paired(a, b, row.paper[k], reference.paper[k])
            if not diffs:
                cells.append(MISSING)
                continue
            cells.append(list(range(len(tests), len(tests) + len(diffs))))
            for metric, d in zip(METRIC_KEYS[cell.metric], diffs, strict=True):
                tests.append((label, columns[k], metric, d))
                flags.append((row.label, reference.label, columns[k]) in primary)
        texts.append((label, cells))
        learnt = _without_learnt_nothing(row, reference, results)
        if learnt is not None:
            texts.append((f"{label}, {LEARNT_LABEL}", learnt))
    corrected = correct([t[3] for t in tests], flags)
    tests = [(*t[:3], c) for t, c in zip(tests, corrected, strict=True)]
    out = [(label, [c if isinstance(c, str) else " / ".join(tests[i][3].text() for i in c)
                    for c in cells]) for label, cells in texts]
    return out, tests


def _seed_pairs(row: Row, reference: Row, results: SweepResults) -> Iterator[tuple]:
    """Per column of the comparison ``row - reference``: ``(k, cell, ref, a, b)`` with both
    cells and their ``{seed: numbers}``, or ``(k, text, None, None, None)`` where there is
    nothing to compare (``""``: a row has no cell there; ``n/a``: a cell has no run)."""
    scale = results.scale
    for k, (cell, ref) in enumerate(zip(row.ours or (), reference.ours or (), strict=True)):
        if not (isinstance(cell, RunCell) and isinstance(ref, RunCell) and cell.at(scale)
                and ref.at(scale)):
            yield k, "", None, None, None
            continue
        a, b = results.seed_numbers(cell), results.seed_numbers(ref)
        if isinstance(a, Missing) or isinstance(b, Missing):
            yield k, MISSING, None, None, None
            continue
        yield k, cell, ref, a, b


#: The label suffix of a comparison over the seeds where neither run learnt nothing.
LEARNT_LABEL = "runs that learnt something"


def _learnt_nothing_seeds(cell: RunCell, results: SweepResults) -> set[str]:
    return {seed for seed, info in results.seed_runs(cell).items()
            if learnt_nothing(info.own, info.constant)}


def _without_learnt_nothing(row: Row, reference: Row, results: SweepResults
                            ) -> list[str | list[int]] | None:
    """The comparison's cells over the seeds where neither run learnt nothing (uncorrected
    tests, a sensitivity analysis); None where no run of either row learnt nothing."""
    cells: list[str | list[int]] = []
    dropped = False
    for k, cell, ref, a, b in _seed_pairs(row, reference, results):
        if isinstance(cell, str):
            cells.append(cell)
            continue
        failed = _learnt_nothing_seeds(cell, results) | _learnt_nothing_seeds(ref, results)
        dropped = dropped or bool(failed & (set(a) & set(b)))
        diffs = paired({s: v for s, v in a.items() if s not in failed},
                       {s: v for s, v in b.items() if s not in failed},
                       row.paper[k], reference.paper[k])
        cells.append(" / ".join(d.text() for d in diffs) if diffs else "no seed left")
    return cells if dropped else None


def _method_remarks(filled: FilledTable) -> list[str]:
    table = filled.table
    primary = [t for t in filled.tests if t[3].family == "primary"]
    declared = sorted({f"{row} − {ref} ({', '.join(cols)})" for row, ref, cols in table.primary})
    family = (f"Primary family (declared before the runs): {'; '.join(declared)}: "
              f"{len(primary)} tests made, corrected together with Holm's method "
              f"(family-wise error {ALPHA:.0%}), verdict by the Holm-adjusted p. Every other "
              "difference is exploratory, its verdict by the Benjamini-Hochberg q over all "
              f"{len(filled.tests)} tests of this table (false discovery rate {ALPHA:.0%}).") \
        if table.primary else (
            "No primary family: every difference is exploratory, its verdict by the "
            f"Benjamini-Hochberg q over all {len(filled.tests)} tests of this table.")
    return [
        "Paired differences: per comparison and per number, the mean ± std over seeds of (row "
        "- reference), a 95 % percentile-bootstrap interval of the mean (scipy.stats.bootstrap, "
        "9999 resamples, seed 0; with a few seeds no wider than their range), the two-sided "
        "paired t-test's p (exact t quantiles, n - 1 degrees of freedom), Holm's p for primary "
        "tests and the BH q for all; and whether the paper's ordering holds or is reversed, or "
        "the row is lower / higher where the paper has no number, or within noise "
        "(robustloc.paper.compare). " + family,
        "Runs that learnt nothing: a run whose median (else mean) translation error on its own "
        f"test is at least {LEARNT_NOTHING_FRACTION:.0%} of the best image-blind constant's "
        "(the coordinate-wise median training position with the mean rotation, scored on the "
        "same test; robustloc.training.mean_pose); the block after the table gives their rate "
        "per row and each affected cell without them. The paired differences include them; a "
        f"comparison's line marked '{LEARNT_LABEL}' repeats it over the seeds where neither "
        "run learnt nothing, with uncorrected p (a sensitivity analysis, outside both "
        "families).",
    ]


def _seed_remarks(table: PaperTable, results: SweepResults) -> list[str]:
    """Where a comparison pairs fewer seeds than a row's cell has: which, and why."""
    scale = results.scale
    out = []
    for row, reference in comparison_pairs(table):
        for cell, ref in zip(row.ours or (), reference.ours or (), strict=True):
            if not (isinstance(cell, RunCell) and isinstance(ref, RunCell) and cell.at(scale)
                    and ref.at(scale)):
                continue
            a, b = results.seed_numbers(cell), results.seed_numbers(ref)
            if isinstance(a, Missing) or isinstance(b, Missing):
                continue
            common = [s for s in a if s in b]
            for who, got in ((row, a), (reference, b)):
                if len(got) > len(common):
                    text = (f"'{who.label}' has {len(got)} seeds ({', '.join(got)}), its paired "
                            f"differences in '{row.label} − {reference.label}' use the "
                            f"{len(common)} both rows have ({', '.join(common) or 'none'}).")
                    if text not in out:
                        out.append(text)
            break
    return out


def cell_values(tables: Sequence[FilledTable], results: SweepResults) -> dict:
    """Every cell of ours in ``tables`` with its per-seed numbers and runs, and each table's
    comparisons, tests and runs that learnt nothing (``cells.json``: robustloc.paper.cells)."""
    scale = results.scale
    out: dict = {"scale": scale, "format": FORMAT}
    notes = list(getattr(results, "notes", []))
    if notes:
        out["notes"] = notes
    out["tables"] = {}
    for filled in tables:
        table, entries = filled.table, []
        columns = _value_columns(table, filled.flat_header)
        for section in table.sections:
            for row in section.rows:
                for k, cell in enumerate(row.ours or ()):
                    if not isinstance(cell, RunCell) or not cell.at(scale):
                        continue
                    got = results.seed_numbers(cell)
                    runs: dict[str, RunInfo] = results.seed_runs(cell)
                    weights = {info.weights for info in runs.values()}
                    entries.append({
                        "row": row.label, "column": columns[k],
                        "paper": row.paper[k], "metric": cell.metric,
                        "sweep": cell.sweep_at(scale),
                        "select": dict(cell.select[scale]),
                        "test": cell.test_at(scale),
                        "weights": weights.pop() if len(weights) == 1 else None,
                        "seeds": None if isinstance(got, Missing) else
                        {s: list(v) for s, v in got.items()},
                        "runs": {s: run_entry(info) for s, info in runs.items()},
                        "missing": got.reason if isinstance(got, Missing) else None,
                    })
        out["tables"][table.key] = {
            "cells": entries,
            "comparisons": [{"comparison": label, "cells": cells}
                            for label, cells in filled.comparisons],
            "tests": [{"comparison": label, "column": column, "metric": metric,
                       "mean": d.mean, "std": d.std, "n": d.n, "paper_delta": d.paper_delta,
                       "p": d.p, "ci": list(d.ci) if d.ci else None, "family": d.family,
                       "holm": d.holm, "bh": d.bh, "verdict": d.verdict}
                      for label, column, metric, d in filled.tests],
            "learnt_nothing": [{"row": label, "rate": rate, "without": texts}
                               for label, rate, texts in filled.learnt],
        }
    return out


def _standin_remark(table: PaperTable, scale: Scale) -> str:
    scenes: list[str] = []
    for cell in table.cells_at(scale):
        if isinstance(cell, RunCell):
            data = cell.select[scale].get("data")
            name = next((s for s, v in SCENES.items() if v[scale] == data), None) if data else (
                SWEEP_SCENES.get(cell.sweep_at(scale)))
            if name and name not in scenes:
                scenes.append(name)
    pairs = ", ".join(f"{SCENE_TITLES[s]} → {SCENES[s][scale]}" for s in scenes)
    return f"Synthetic stand-ins (paper scene → data config): {pairs}."


def _caption(filled: FilledTable) -> str:
    t = filled.table
    if not t.number:
        return f"This code's table {t.key}: {t.title}"
    return f"Table {t.number} of the paper ({t.label}): {t.title}"


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def to_markdown(filled: FilledTable) -> str:
    """The table as GitHub Markdown: a heading, the table, then notes."""
    lead = [""] if filled.has_group_column else []
    out = [f"### {_caption(filled)}", ""]
    if filled.scale in SCALE_WARNINGS:
        out += [f"> **{SCALE_WARNINGS[filled.scale].split(':')[0]}.**", ""]
    head = lead + [filled.table.stub] + filled.flat_header
    out.append("| " + " | ".join(_md_escape(h) for h in head) + " |")
    out.append("|" + "|".join("---" for _ in head) + "|")
    for block in filled.blocks:
        if block.heading:
            cells = lead + [f"*{block.heading}*"] + [""] * len(filled.flat_header)
            out.append("| " + " | ".join(_md_escape(c) for c in cells) + " |")
        for i, row in enumerate(block.rows):
            cells = ([block.group if i == 0 else ""] if lead else []) + row
            out.append("| " + " | ".join(_md_escape(c) for c in cells) + " |")
    out.append("")
    columns = _value_columns(filled.table, filled.flat_header)
    if filled.learnt:
        head = ["Runs that learnt nothing (this code)", "rate", *columns]
        out.append("| " + " | ".join(_md_escape(h) for h in head) + " |")
        out.append("|" + "|".join("---" for _ in head) + "|")
        for label, rate, texts in filled.learnt:
            out.append("| " + " | ".join(_md_escape(c) for c in [label, rate, *texts]) + " |")
        out.append("")
    if filled.comparisons:
        head = ["Paired difference (this code)", *columns]
        out.append("| " + " | ".join(_md_escape(h) for h in head) + " |")
        out.append("|" + "|".join("---" for _ in head) + "|")
        for label, cells in filled.comparisons:
            out.append("| " + " | ".join(_md_escape(c) for c in [label, *cells]) + " |")
        out.append("")
    for remark in filled.remarks:
        out.append(f"- {remark}")
    for k, note in enumerate(filled.notes, 1):
        out.append(f"- [{k}] {note}")
    return "\n".join(out).rstrip() + "\n"


_TEX_SPECIAL = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
    "°": r"$^\circ$", "→": r"$\rightarrow$",
}


def tex_escape(text: str) -> str:
    """Escape LaTeX's special characters (``°`` becomes ``$^\\circ$``, ``→`` an arrow)."""
    return "".join(_TEX_SPECIAL.get(ch, ch) for ch in text)


def _tex_cell(text: str) -> str:
    if text.startswith(MISSING + " ["):
        return f"{MISSING}\\textsuperscript{{{text[len(MISSING) + 2:-1]}}}"
    return tex_escape(text)


def to_latex(filled: FilledTable) -> str:
    """The table as a LaTeX ``table`` (``table*`` where the paper's is two columns wide) float
    with a booktabs ``tabular``; needs the ``booktabs`` and ``multirow`` packages."""
    lead = 1 if filled.has_group_column else 0
    n_values = len(filled.flat_header)
    env = "table*" if filled.table.wide else "table"
    out = [
        f"% Table {filled.table.number} of RobustLoc (AAAI 2023), {filled.table.label}: the "
        "paper's numbers beside this code's.",
        "% Needs \\usepackage{booktabs,multirow}.",
        f"\\begin{{{env}}}[!htp]\\footnotesize",
        "\\centering",
        f"\\begin{{tabular}}{{{'l' * (1 + lead)}{'c' * n_values}}}",
        "\\toprule",
    ]
    for level, header in enumerate(filled.header):
        first = [tex_escape(filled.table.stub) if level == len(filled.header) - 1 else ""]
        cells = [""] * lead + first
        rules, col = [], 2 + lead
        for text, span in header:
            cells.append(f"\\multicolumn{{{span}}}{{c}}{{{tex_escape(text)}}}" if span > 1
                         else tex_escape(text))
            if span > 1:
                rules.append(f"\\cmidrule(lr){{{col}-{col + span - 1}}}")
            col += span
        out.append(" & ".join(cells) + " \\\\")
        if rules:
            out.append(" ".join(rules))
    for block in filled.blocks:
        out.append("\\midrule")
        if block.heading:
            heading = f"\\multicolumn{{{n_values}}}{{c}}{{{tex_escape(block.heading)}}}"
            out.append(" & ".join([""] * (lead + 1) + [heading]) + " \\\\")
            out.append("\\midrule")
        for i, row in enumerate(block.rows):
            cells = [_tex_cell(c) for c in row]
            if lead:
                group = (f"\\multirow{{{len(block.rows)}}}{{*}}{{{tex_escape(block.group)}}}"
                         if i == 0 and block.group else "")
                cells.insert(0, group)
            out.append(" & ".join(cells) + " \\\\")
    out += ["\\bottomrule", "\\end{tabular}"]
    notes = [tex_escape(r) for r in filled.remarks]
    notes += [f"\\textsuperscript{{{k}}}{tex_escape(n)}" for k, n in enumerate(filled.notes, 1)]
    if notes:
        out += ["", "\\smallskip", "\\begin{minipage}{\\linewidth}\\scriptsize",
                "\\\\\n".join(notes), "\\end{minipage}"]
    out += [
        f"\\caption{{{tex_escape(_caption(filled))}}}",
        f"\\label{{tab:repro:{filled.table.key}}}",
        f"\\end{{{env}}}",
    ]
    return "\n".join(out) + "\n"


def write_tables(
    sweeps: Path | SweepResults, out: Path, scale: Scale, keys: Sequence[str] | None = None,
    provenance: str | None = None, allow_mixed_hosts: bool = False,
) -> list[FilledTable]:
    """Write ``<out>/<key>.md``, ``<out>/<key>.tex`` per table and ``<out>/tables.md`` /
    ``tables.tex`` with all of them, and, read from a sweeps folder, ``<out>/<key>_curves.png``
    / ``.csv`` (the cumulative error curves, :mod:`robustloc.paper.curves`) for each table
    with a finished run; return the filled tables. ``sweeps``: the sweeps folder,
    or a source of numbers (:mod:`robustloc.paper.cells`); ``keys``: the tables (default: every
    table that exists at ``scale``); ``provenance`` (what wrote them, at which commit, on which
    machine) becomes the first remark of every table. Raises :class:`MixedRuns` before anything
    is written (see :func:`fill`)."""
    results = sweeps if not isinstance(sweeps, str | Path) else SweepResults(Path(sweeps), scale)
    out = Path(out)
    keys = keys or [k for k, t in TABLES.items() if scale in t.scales]
    filled = [fill(TABLES[k], results, allow_mixed_hosts) for k in keys]
    out.mkdir(parents=True, exist_ok=True)
    for f in filled:
        f.remarks[0:0] = ([provenance] if provenance else []) + list(
            getattr(results, "notes", []))
        # The curves need the runs' trajectories, which a source of numbers alone lacks.
        panels = table_curves(f.table, results) if isinstance(results, SweepResults) else {}
        if panels:
            png, csv = write_error_curves(out / f"{f.table.key}_curves", panels,
                                          title=_caption(f))
            f.remarks.append(f"Cumulative error curves of these runs (a line per network, the "
                             f"seeds' range as a band): [{png.name}]({png.name}), the numbers "
                             f"in {csv.name}.")
    md_all, tex_all = [_index_heading(scale)], []
    for f in filled:
        md, tex = to_markdown(f), to_latex(f)
        atomic_write(out / f"{f.table.key}.md", md)
        atomic_write(out / f"{f.table.key}.tex", tex)
        md_all.append(md)
        tex_all.append(tex)
    atomic_write(out / "tables.md", "\n".join(md_all))
    atomic_write(out / "tables.tex", "\n".join(tex_all))
    if SEEDS[scale]:
        atomic_write(out / "cells.json", json.dumps(cell_values(filled, results), indent=1) + "\n")
    return filled


def _index_heading(scale: Scale) -> str:
    if scale in SCALE_WARNINGS:
        return (f"# RobustLoc tables: {scale} scale\n\n"
                f"> **{SCALE_WARNINGS[scale]}**\n")
    return "# RobustLoc tables: paper scale\n\nThe paper's numbers beside this code's.\n"


