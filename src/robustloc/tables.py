"""The paper's tables: published numbers, a reader of sweep outputs, Markdown / LaTeX writers.

Each of the six result tables of RobustLoc (AAAI 2023, ``shared/paper/robustloc_aaai23.tex``) is a
:class:`PaperTable`: its rows and columns in the paper's layout with the published numbers typed in
from the tex (each table cites its number and ``\\label``), and, for the cells this code
reproduces, a :class:`RunCell` (or :class:`BenchCell`) saying which sweep run holds our number.

Sweep outputs are Hydra multirun folders, one per sweep config ``experiments/sweep/<scale>/<name>
.yaml``, laid out ``<sweeps>/<name>/<override_dirname>/`` with ``results.json`` (the training
app's ``{"status", "error", "overrides", "val", "test", "best_ckpt"}``) and ``.hydra/overrides
.yaml``. A run is found by its overrides: the run of sweep ``scale/name`` whose values of the keys
that the sweep varies equal the cell's. A cell whose run failed, never finished or is absent is
written as ``n/a [k]`` with the reason in note ``[k]``; the rest of the table is still written.

Numbers: translation errors in metres, rotation errors in degrees; a paper cell ``"t / r"`` is
translation / rotation as in the paper; ``"-"`` is the paper's "no data provided".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import yaml

from robustloc._io import atomic_write

Scale = Literal["smoke", "paper"]
SCALES: tuple[Scale, ...] = ("smoke", "paper")

#: Paper scene -> Hydra data config name, per scale. The smoke-scale names are synthetic
#: stand-ins, all different so that no two cells of the tables are one experiment (the split
#: variants ``synth_robotcar_within``, ``synth_loop_a/_b`` and the perturbed scenes are configs in
#: ``experiments/data``; the sweep configs under ``experiments/sweep/smoke`` use the same names).
SCENES: dict[str, dict[Scale, str]] = {
    "loop_cross": {"paper": "robotcar_loop_cross_day", "smoke": "synth_robotcar"},
    "loop_within": {"paper": "robotcar_loop_within_day", "smoke": "synth_robotcar_within"},
    "full": {"paper": "robotcar_full", "smoke": "synth_loop"},
    "business_campus": {"paper": "4seasons_business_campus", "smoke": "synth_loop_a"},
    "neighborhood": {"paper": "4seasons_neighborhood", "smoke": "synth_loop_b"},
    "old_town": {"paper": "4seasons_old_town", "smoke": "synth_loop_hard"},
    "perturbed_medium": {"paper": "robotcar_perturbed_medium", "smoke": "synth_robotcar_medium"},
    "perturbed_hard": {"paper": "robotcar_perturbed_hard", "smoke": "synth_robotcar_hard"},
}

#: Scene names as the paper writes them.
SCENE_TITLES: dict[str, str] = {
    "loop_cross": "Loop (cross-day)",
    "loop_within": "Loop (within-day)",
    "full": "Full",
    "business_campus": "Business Campus",
    "neighborhood": "Neighborhood",
    "old_town": "Old Town",
    "perturbed_medium": "Perturbed Medium",
    "perturbed_hard": "Perturbed Hard",
}

Metric = Literal["mean", "median", "t_mean", "r_mean"]
_METRIC_KEYS: dict[str, tuple[str, ...]] = {
    "mean": ("t_mean", "r_mean"),
    "median": ("t_median", "r_median"),
    "t_mean": ("t_mean",),
    "r_mean": ("r_mean",),
}


@dataclass(frozen=True)
class RunCell:
    """Our number from one training run.

    ``sweep`` names the sweep config (``experiments/sweep/<scale>/<sweep>.yaml``) and its output
    folder ``<sweeps>/<sweep>`` (or, per scale, ``{scale: sweep}``: a run shared with another
    table at one scale only); ``select[scale]`` the values of the overrides that sweep varies
    which identify the run; ``metric`` which test errors the cell shows (``mean``: ``t_mean /
    r_mean``, ``median``: ``t_median / r_median``, or one of them alone).
    """

    sweep: str | Mapping[str, str]
    select: Mapping[str, Mapping[str, str]]
    metric: Metric

    def sweep_at(self, scale: Scale) -> str:
        """The sweep that holds this cell at ``scale``."""
        return self.sweep if isinstance(self.sweep, str) else self.sweep[scale]


@dataclass(frozen=True)
class BenchCell:
    """Our speed (iterations per second) at ``n_frames`` from ``<sweeps>/<sweep>/benchmark.json``.

    That file (written by ``robustloc.reproduce`` from ``benchmarks/bench_network.py`` on the
    machine that ran the sweeps) is ``{"status": "ok"|"failed", "error": str|null, "device": str,
    "command": str, "iters_per_s": {"<n_frames>": float}}``.
    """

    sweep: str
    n_frames: int


Cell = RunCell | BenchCell


@dataclass(frozen=True)
class Row:
    """One row of a paper table: its label, the published values, and where ours come from.

    ``paper`` holds one string per value column, exactly as published (``"-"``: no data; ``""``: a
    cell left blank in the paper). ``ours`` (same length, ``None`` for a cell we do not reproduce)
    is set on the rows this code reproduces; ``ours_label`` names our row where the table shows our
    numbers as extra rows.
    """

    label: str
    paper: tuple[str, ...]
    ours: tuple[Cell | None, ...] | None = None
    ours_label: str = ""


@dataclass(frozen=True)
class Section:
    """A block of rows between two rules; ``group`` is a label spanning the block's rows in a
    leading column (the paper's rotated "+ Extra Data" / "CPR Only"), ``heading`` a sub-heading
    that replaces the value columns' header for this block (the paper's Table 5)."""

    rows: tuple[Row, ...]
    group: str = ""
    heading: str = ""


@dataclass(frozen=True)
class PaperTable:
    """A table of the paper in its layout.

    ``ours_as="row"``: our numbers are an extra row right after each reproduced row (comparison
    tables, the frames table); ``"column"``: every value column is split into the paper's and
    ours (the ablation and graph tables, whose rows are all ours).
    """

    key: str
    number: int
    label: str
    title: str
    stub: str
    columns: tuple[str, ...]
    sections: tuple[Section, ...]
    ours_as: Literal["row", "column"]
    groups: tuple[tuple[str, int], ...] = ()
    notes: tuple[str, ...] = ()
    wide: bool = False

    @property
    def cells(self) -> list[Cell]:
        """Every cell of ours in the table, in reading order."""
        return [c for s in self.sections for r in s.rows for c in (r.ours or ()) if c is not None]


def _same(value: str, key: str = "data") -> dict[str, dict[str, str]]:
    return {scale: {key: value} for scale in SCALES}


def _scene(scene: str) -> dict[str, dict[str, str]]:
    return {scale: {"data": SCENES[scene][scale]} for scale in SCALES}


def _mean_median(sweep: str, selects: Sequence[Mapping[str, Mapping[str, str]]]) -> tuple:
    return tuple(
        RunCell(sweep, sel, metric) for sel in selects for metric in ("mean", "median")
    )


_OURS = "RobustLoc (this code)"
_MEAN_MEDIAN = ("Mean", "Median") * 3

ROBOTCAR = PaperTable(
    key="robotcar",
    number=1,
    label="tab:robotcar",
    title="Median and mean translation/rotation estimation error (m/°) on the Oxford RobotCar "
    "dataset.",
    stub="Model",
    groups=(("Loop (cross-day)", 2), ("Loop (within-day)", 2), ("Full", 2)),
    columns=_MEAN_MEDIAN,
    ours_as="row",
    wide=True,
    sections=(
        Section(
            group="+ Extra Data",
            rows=(
                Row("GNNMapNet + post.", ("7.96 / 2.56", "-", "-", "-", "17.35 / 3.47", "-")),
                Row("ADPoseNet", ("-", "-", "-", "6.40 / 3.09", "-", "33.82 / 6.77")),
                Row("ADMapNet", ("-", "-", "-", "6.45 / 2.98", "-", "19.18 / 4.60")),
                Row("MapNet+", ("8.17 / 2.62", "-", "-", "-", "30.3 / 7.8", "")),
                Row("MapNet+ + post.", ("6.73 / 2.23", "-", "-", "-", "29.5 / 7.8", "-")),
            ),
        ),
        Section(
            group="CPR Only",
            rows=(
                Row("GeoPoseNet", ("27.05 / 18.54", "6.34 / 2.06", "-", "-", "125.6 / 27.1",
                                   "107.6 / 22.5")),
                Row("MapNet", ("9.30 / 3.71", "5.35 / 1.61", "-", "-", "41.4 / 12.5",
                               "17.94 / 6.68")),
                Row("LsG", ("9.08 / 3.43", "-", "-", "-", "31.65 / 4.51", "-")),
                Row("AtLoc", ("8.74 / 4.63", "5.37 / 2.12", "-", "-", "29.6 / 12.4",
                              "11.1 / 5.28")),
                Row("AtLoc+", ("7.53 / 3.61", "4.06 / 1.98", "-", "-", "21.0 / 6.15",
                               "6.40 / 1.50")),
                Row("CoordiNet", ("-", "-", "4.06 / 1.44", "2.42 / 0.88", "14.96 / 5.74",
                                  "3.55 / 1.14")),
                Row(
                    "RobustLoc (ours)",
                    ("4.68 / 2.67", "3.70 / 1.50", "2.49 / 1.40", "1.97 / 0.84", "9.37 / 2.47",
                     "5.93 / 1.06"),
                    ours=_mean_median(
                        "robotcar",
                        [_scene("loop_cross"), _scene("loop_within"), _scene("full")],
                    ),
                    ours_label=_OURS,
                ),
            ),
        ),
    ),
    notes=("'-': no data provided (as in the paper); the paper leaves MapNet+'s Full median "
           "blank.",),
)

FOURSEASONS = PaperTable(
    key="4seasons",
    number=2,
    label="tab:4seasons",
    title="Median and mean translation/rotation estimation error (m/°) on the 4Seasons dataset.",
    stub="Model",
    groups=(("Business Campus", 2), ("Neighborhood", 2), ("Old Town", 2)),
    columns=_MEAN_MEDIAN,
    ours_as="row",
    wide=True,
    sections=(
        Section(
            rows=(
                Row("GeoPoseNet", ("11.04 / 5.78", "5.93 / 2.03", "2.87 / 1.30", "1.92 / 0.88",
                                   "64.81 / 6.67", "15.03 / 1.57")),
                Row("MapNet", ("10.35 / 3.78", "5.66 / 1.83", "2.81 / 1.05", "1.89 / 0.92",
                               "46.56 / 7.14", "16.52 / 2.12")),
                Row("GNNMapNet", ("7.69 / 4.34", "5.52 / 2.16", "3.02 / 2.92", "2.14 / 1.45",
                                  "41.54 / 7.30", "19.23 / 3.26")),
                Row("AtLoc", ("11.53 / 4.84", "5.81 / 1.50", "2.80 / 1.16", "1.83 / 0.93",
                              "84.17 / 7.81", "17.10 / 1.73")),
                Row("AtLoc+", ("13.70 / 6.41", "5.58 / 1.94", "2.33 / 1.39", "1.61 / 0.88",
                               "68.40 / 5.51", "14.52 / 1.69")),
                Row("IRPNet", ("10.95 / 5.38", "5.91 / 1.82", "3.17 / 2.85", "1.98 / 0.90",
                               "55.86 / 6.97", "17.33 / 3.11")),
                Row("CoordiNet", ("11.52 / 3.44", "6.44 / 1.38", "1.72 / 0.86", "1.37 / 0.69",
                                  "43.68 / 3.58", "11.83 / 1.36")),
                Row(
                    "RobustLoc (ours)",
                    ("4.28 / 2.04", "2.55 / 1.50", "1.36 / 0.83", "1.00 / 0.65", "21.65 / 2.41",
                     "5.52 / 1.05"),
                    ours=_mean_median(
                        "4seasons",
                        [_scene("business_campus"), _scene("neighborhood"), _scene("old_town")],
                    ),
                    ours_label=_OURS,
                ),
            )
        ),
    ),
)

PERTURBED = PaperTable(
    key="perturbed",
    number=3,
    label="tab:noisy robotcar",
    title="Median and mean translation/rotation estimation error (m/°) on the Perturbed RobotCar "
    "dataset.",
    stub="Model",
    groups=(("Medium", 2), ("Hard", 2), ("Hard (+ noisy training)", 2)),
    columns=_MEAN_MEDIAN,
    ours_as="row",
    wide=True,
    sections=(
        Section(
            rows=(
                Row("GeoPoseNet", ("20.47 / 8.76", "8.70 / 2.30", "41.71 / 17.63", "14.02 / 3.13",
                                   "24.03 / 11.14", "7.14 / 1.70")),
                Row("MapNet", ("17.93 / 7.01", "6.89 / 2.00", "49.36 / 20.01", "18.37 / 2.58",
                               "21.22 / 8.38", "6.38 / 1.97")),
                Row("GNNMapNet", ("16.17 / 7.24", "8.02 / 2.35", "73.97 / 35.57",
                                  "61.47 / 19.73", "14.55 / 7.62", "6.69 / 1.57")),
                Row("AtLoc", ("19.92 / 7.25", "7.26 / 1.74", "52.56 / 23.46", "15.01 / 3.17",
                              "23.48 / 11.43", "7.42 / 2.38")),
                Row("AtLoc+", ("17.68 / 7.48", "6.19 / 1.80", "37.92 / 18.65", "12.17 / 2.93",
                               "22.61 / 11.23", "6.21 / 1.83")),
                Row("IRPNet", ("16.35 / 7.56", "8.71 / 2.28", "45.72 / 21.84", "17.99 / 3.50",
                               "24.73 / 11.20", "6.73 / 1.82")),
                Row("CoordiNet", ("17.67 / 6.66", "7.63 / 1.79", "44.11 / 16.42", "17.21 / 2.70",
                                  "24.06 / 12.27", "6.25 / 1.61")),
                Row(
                    "RobustLoc (ours)",
                    ("8.12 / 3.83", "5.34 / 1.53", "27.75 / 9.70", "11.59 / 2.64", "10.06 / 4.95",
                     "5.18 / 1.43"),
                    ours=_mean_median("perturbed",
                                      [_scene("perturbed_medium"), _scene("perturbed_hard")])
                    + _mean_median("perturbed_noisy", [_scene("perturbed_hard")]),
                    ours_label=_OURS,
                ),
            )
        ),
    ),
)


def _ablation(select: Mapping[str, Mapping[str, str]], sweep: str = "ablation") -> tuple:
    return (RunCell(sweep, select, "mean"),)


#: The paper's model on Loop (cross-day) is one configuration wherever it appears.
_FULL_MODEL = (RunCell("robotcar", _scene("loop_cross"), "mean"),)

ABLATION = PaperTable(
    key="ablation",
    number=4,
    label="tab:ablation study",
    title="Ablation study, diffusion design, and augmentation design comparison on the Oxford "
    "RobotCar dataset.",
    stub="Method",
    columns=("Mean Error (m/°) on Loop (c.)",),
    ours_as="column",
    sections=(
        Section(
            rows=(
                Row("base model", ("8.38 / 4.29",), _ablation(_same("base", "ablation"))),
                Row("+ feature map graph", ("7.01 / 3.86",),
                    _ablation(_same("plus_feature_graph", "ablation"))),
                Row("+ vector embedding graph", ("6.24 / 3.21",),
                    _ablation(_same("plus_vector_graph", "ablation"))),
                Row("+ diffusion", ("5.53 / 2.95",),
                    _ablation(_same("plus_diffusion", "ablation"))),
                Row("+ branched decoder", ("5.14 / 2.79",),
                    _ablation(_same("plus_branched_decoder", "ablation"))),
                Row("+ multi-level decoding", ("4.68 / 2.67",), _FULL_MODEL),
            )
        ),
        Section(
            rows=(
                Row("diffusion at stage 3", ("5.27 / 2.90",),
                    _ablation(_same("stage3", "diffusion_stage"), "ablation_diffusion")),
                Row("diffusion at stage 3,4", ("4.86 / 3.18",),
                    _ablation(_same("stage34", "diffusion_stage"), "ablation_diffusion")),
                Row("diffusion at stage 4", ("4.68 / 2.67",), _FULL_MODEL),
                Row("multi-layer concatenation", ("5.80 / 3.26",),
                    _ablation(_same("multi_layer_concat", "ablation"))),
            )
        ),
        Section(
            rows=(
                Row("more augmentation", ("4.68 / 2.67",), _FULL_MODEL),
                Row("less augmentation", ("5.32 / 3.17",),
                    _ablation(_same("less", "augmentation"), "ablation_augmentation")),
            )
        ),
    ),
    notes=("'+ multi-level decoding', 'diffusion at stage 4' and 'more augmentation' are the "
           "full model on Loop (cross-day), as in Table 1 (the paper gives all four 4.68 / 2.67): "
           "here they are that one run of Table 1.",),
)


def _graph(graph: str) -> tuple:
    return (RunCell("graph", _same(graph, "graph"), "mean"),)


def _rotation(rotation: str) -> tuple:
    return (RunCell("rotation", _same(rotation, "rotation"), "r_mean"),)


GRAPH_ROTATION = PaperTable(
    key="graph_rotation",
    number=5,
    label="tab:graph",
    title="Graph design comparison on the Oxford RobotCar dataset and rotation representation "
    "comparison on the 4Seasons dataset.",
    stub="Method",
    columns=("Mean Error (m/°) on Full",),
    ours_as="column",
    sections=(
        Section(
            rows=(
                Row("grid graph", ("15.67 / 2.95",), _graph("grid")),
                Row("self-cross graph", ("15.31 / 3.28",), _graph("self_cross")),
                Row("complete graph", ("9.37 / 2.47",),
                    (RunCell("robotcar", _scene("full"), "mean"),)),
            )
        ),
        Section(
            heading="Mean Error (°) on Business Campus",
            rows=(
                Row("quaternion", ("2.23",), _rotation("quat")),
                Row("Lie group", ("2.20",), _rotation("lie")),
                Row("rotation matrix", ("2.25",), _rotation("matrix")),
                Row("log (quaternion)", ("2.04",),
                    (RunCell("4seasons", _scene("business_campus"), "r_mean"),)),
            ),
        ),
    ),
)

FRAME_COUNTS = (3, 5, 7, 9, 11)
#: Frames per window in every table but Table 6, per scale: the paper's Loop (cross-day) result
#: (4.68 m) is the 9-frame column of its Table 6; the smoke scale uses 3 (a third of the cost).
TABLE_FRAMES: dict[Scale, int] = {"paper": 9, "smoke": 3}


def _frames_cell(n: int) -> RunCell:
    """Table 6's error at ``n`` frames: Table 1's Loop (cross-day) run at the scale whose other
    tables use ``n`` frames, else the frames sweep's run."""
    sweep = {sc: "robotcar" if n == TABLE_FRAMES[sc] else "frames" for sc in SCALES}
    select = {sc: {"data": SCENES["loop_cross"][sc]} if n == TABLE_FRAMES[sc]
              else {"data.n_frames": str(n)} for sc in SCALES}
    return RunCell(sweep, select, "t_mean")

FRAMES = PaperTable(
    key="frames",
    number=6,
    label="tab:additional insight",
    title="The performance using different numbers of frames on the Oxford RobotCar Loop "
    "(cross-day).",
    stub="#frames",
    columns=tuple(str(n) for n in FRAME_COUNTS),
    ours_as="row",
    sections=(
        Section(
            rows=(
                Row("Speed (iters/s)", ("56", "55", "53", "52", "50"),
                    tuple(BenchCell("frames", n) for n in FRAME_COUNTS),
                    "Speed (iters/s), this code"),
                Row("Mean Error (m)", ("5.28", "5.09", "4.96", "4.68", "4.72"),
                    tuple(_frames_cell(n) for n in FRAME_COUNTS),
                    "Mean Error (m), this code"),
            )
        ),
    ),
    notes=("The column of the frame count that every other table uses (9 in the paper, where it "
           "reads 4.68 m as in Table 1; 3 at smoke scale) is Table 1's Loop (cross-day) run.",),
)

#: The paper's result tables in the paper's order, by key.
TABLES: dict[str, PaperTable] = {
    t.key: t for t in (ROBOTCAR, FOURSEASONS, PERTURBED, ABLATION, GRAPH_ROTATION, FRAMES)
}

#: The paper scene of each sweep whose config fixes the scene (the cells do not select on data).
SWEEP_SCENES: dict[str, str] = {
    "ablation": "loop_cross",
    "ablation_diffusion": "loop_cross",
    "ablation_augmentation": "loop_cross",
    "graph": "full",
    "rotation": "business_campus",
    "frames": "loop_cross",
}


def sweep_keys(sweep: str, scale: Scale) -> frozenset[str]:
    """The override keys that identify a run of ``sweep`` (all keys its cells select on)."""
    return frozenset(
        k
        for t in TABLES.values()
        for c in t.cells
        if isinstance(c, RunCell) and c.sweep_at(scale) == sweep
        for k in c.select[scale]
    )


def sweep_cells(sweep: str, scale: Scale) -> list[dict[str, str]]:
    """The distinct runs (their identifying overrides) that the tables read from ``sweep``."""
    seen: list[dict[str, str]] = []
    for t in TABLES.values():
        for c in t.cells:
            if (isinstance(c, RunCell) and c.sweep_at(scale) == sweep
                    and dict(c.select[scale]) not in seen):
                seen.append(dict(c.select[scale]))
    return seen


def sweep_names() -> list[str]:
    """Every sweep the tables read (at either scale), in table order."""
    names: list[str] = []
    for t in TABLES.values():
        for c in t.cells:
            for scale in SCALES:
                name = c.sweep_at(scale) if isinstance(c, RunCell) else c.sweep
                if name not in names:
                    names.append(name)
    return names


# --------------------------------------------------------------------------------------------
# Reading sweep outputs


@dataclass(frozen=True)
class RunRecord:
    """One Hydra run folder: its overrides (``key -> value``, ``+``/``++`` dropped), outcome
    (``ok``, ``failed``, ``unfinished``: no ``results.json``, ``unreadable``), error text and the
    test metrics of ``results.json``."""

    run_dir: Path
    overrides: dict[str, str]
    status: str
    error: str | None
    test: dict[str, float] | None
    mtime: float


def parse_override(text: str) -> tuple[str, str]:
    """``"+data.n_frames=3"`` -> ``("data.n_frames", "3")``; raises ValueError if no ``=``."""
    key, sep, value = text.partition("=")
    if not sep:
        raise ValueError(f"override {text!r} is not of the form key=value")
    return key.lstrip("+~"), value


def _read_overrides(run_dir: Path, results: Mapping | None) -> dict[str, str]:
    path = run_dir / ".hydra" / "overrides.yaml"
    if path.is_file():
        items = yaml.safe_load(path.read_text()) or []
    elif results is not None:
        items = results.get("overrides") or []
    else:
        items = []
    if not isinstance(items, list):
        raise ValueError(f"{path}: expected a YAML list of key=value overrides")
    return dict(parse_override(str(item)) for item in items)


def read_run(run_dir: Path) -> RunRecord:
    """Read one run folder (never raises on a broken run: it becomes ``unreadable``)."""
    results_path = run_dir / "results.json"
    results: dict | None = None
    status, error, test = "unfinished", "no results.json", None
    mtime = (run_dir / ".hydra").stat().st_mtime if (run_dir / ".hydra").exists() else 0.0
    if results_path.is_file():
        mtime = results_path.stat().st_mtime
        try:
            results = json.loads(results_path.read_text())
            if not isinstance(results, dict):
                raise ValueError("expected a JSON object")
        except ValueError as exc:
            status, error = "unreadable", f"{results_path.name} is not valid JSON ({exc})"
            results = None
        else:
            status = str(results.get("status"))
            error = results.get("error")
            test = results.get("test")
            if status not in ("ok", "failed"):
                status, error = "unreadable", f"results.json status {status!r} is not ok/failed"
    try:
        overrides = _read_overrides(run_dir, results)
    except (ValueError, yaml.YAMLError) as exc:
        return RunRecord(run_dir, {}, "unreadable", str(exc).splitlines()[0], None, mtime)
    return RunRecord(run_dir, overrides, status, error, test, mtime)


def read_runs(sweep_dir: Path) -> list[RunRecord]:
    """Every run folder below ``sweep_dir`` (a folder holding ``results.json`` or ``.hydra``)."""
    if not sweep_dir.is_dir():
        return []
    dirs = {p.parent for p in sweep_dir.rglob("results.json")}
    dirs |= {p.parent.parent for p in sweep_dir.rglob(".hydra/overrides.yaml")}
    return sorted((read_run(d) for d in dirs), key=lambda r: str(r.run_dir))


@dataclass(frozen=True)
class Missing:
    """A cell we could not fill, and why."""

    reason: str


def _summary(text: object) -> str:
    """One line of an error text: the exception line of a traceback, else the first line."""
    lines = [line.strip() for line in str(text or "").strip().splitlines() if line.strip()]
    if not lines:
        return ""
    return lines[-1] if lines[0].startswith("Traceback") else lines[0]


def _describe(select: Mapping[str, str]) -> str:
    return " ".join(f"{k}={v}" for k, v in sorted(select.items())) or "(defaults)"


class SweepResults:
    """The outputs under ``sweeps_root`` (one folder per sweep), read once, looked up by cell."""

    def __init__(self, sweeps_root: Path, scale: Scale) -> None:
        self.root = Path(sweeps_root)
        self.scale = scale
        self._runs: dict[str, list[RunRecord]] = {}

    def runs(self, sweep: str) -> list[RunRecord]:
        if sweep not in self._runs:
            self._runs[sweep] = read_runs(self.root / sweep)
        return self._runs[sweep]

    def _rel(self, path: Path) -> str:
        try:
            return str(path.relative_to(self.root))
        except ValueError:
            return str(path)

    def find(self, cell: RunCell) -> RunRecord | Missing:
        """The run that holds ``cell``: the newest ``ok`` run matching it, else the newest other."""
        sweep = cell.sweep_at(self.scale)
        sweep_dir = self.root / sweep
        want = dict(cell.select[self.scale])
        keys = sweep_keys(sweep, self.scale)
        sweep_id = f"{self.scale}/{sweep}"
        if not sweep_dir.is_dir():
            return Missing(f"not run: {self._rel(sweep_dir)}/ does not exist "
                           f"(sweep {sweep_id} has not been run)")
        matches = [
            r
            for r in self.runs(sweep)
            if r.overrides.get("sweep") == sweep_id
            and {k: v for k, v in r.overrides.items() if k in keys} == want
        ]
        if not matches:
            return Missing(f"not run: no run of sweep {sweep_id} with {_describe(want)} in "
                           f"{self._rel(sweep_dir)}/")
        ok = [r for r in matches if r.status == "ok"]
        return max(ok or matches, key=lambda r: r.mtime)

    def value(self, cell: Cell) -> str | Missing:
        """The formatted value of ``cell``, or why it is missing."""
        if isinstance(cell, BenchCell):
            return self._bench(cell)
        run = self.find(cell)
        if isinstance(run, Missing):
            return run
        where = self._rel(run.run_dir)
        if run.status == "failed":
            return Missing(f"run failed: {_summary(run.error) or 'no error message'} ({where})")
        if run.status == "unfinished":
            return Missing(f"run did not finish: no results.json ({where})")
        if run.status != "ok":
            return Missing(f"run unreadable: {run.error} ({where})")
        if not isinstance(run.test, Mapping):
            return Missing(f"run has no test metrics ({where})")
        numbers = []
        for key in _METRIC_KEYS[cell.metric]:
            value = run.test.get(key)
            if not isinstance(value, int | float):
                return Missing(f"run has no test metric {key} ({where})")
            numbers.append(_fmt(float(value)))
        return " / ".join(numbers)

    def bench(self, sweep: str) -> dict | Missing:
        path = self.root / sweep / "benchmark.json"
        if not path.is_file():
            return Missing(f"benchmark not run: {self._rel(path)} does not exist")
        try:
            data = json.loads(path.read_text())
            if not isinstance(data, dict):
                raise ValueError("expected a JSON object")
        except ValueError as exc:
            return Missing(f"{self._rel(path)} is not valid JSON ({exc})")
        if data.get("status") != "ok":
            error = _summary(data.get("error")) or "no error message"
            return Missing(f"benchmark failed: {error} ({self._rel(path)})")
        return data

    def _bench(self, cell: BenchCell) -> str | Missing:
        data = self.bench(cell.sweep)
        if isinstance(data, Missing):
            return data
        value = (data.get("iters_per_s") or {}).get(str(cell.n_frames))
        if not isinstance(value, int | float):
            return Missing(f"benchmark has no speed for {cell.n_frames} frames "
                           f"({self._rel(self.root / cell.sweep / 'benchmark.json')})")
        return f"{float(value):.3g}"


def _fmt(value: float) -> str:
    return f"{value:.2f}" if math.isfinite(value) else str(value)


# --------------------------------------------------------------------------------------------
# Filling a table and writing it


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

    @property
    def has_group_column(self) -> bool:
        return any(b.group for b in self.blocks)

    @property
    def missing(self) -> int:
        return sum(cell.startswith(MISSING) for b in self.blocks for r in b.rows for cell in r[1:])

    @property
    def filled(self) -> int:
        return len(self.table.cells) - self.missing


MISSING = "n/a"
SMOKE_WARNING = ("Synthetic smoke-scale numbers, not a reproduction: the 'this code' numbers "
                  "come from tiny models trained for a few steps on synthetic stand-in scenes. "
                  "They show that the sweep machinery runs end to end and are not comparable with "
                  "the paper's numbers.")


def _ours_label(row: Row, scale: Scale) -> str:
    label = row.ours_label or _OURS
    return f"{label} [smoke]" if scale == "smoke" else label


def fill(table: PaperTable, results: SweepResults) -> FilledTable:
    """Put our numbers (or ``n/a [k]``) into ``table``'s layout."""
    notes: list[str] = []

    def render(cell: Cell | None) -> str:
        if cell is None:
            return ""
        value = results.value(cell)
        if isinstance(value, str):
            return value
        if value.reason not in notes:
            notes.append(value.reason)
        return f"{MISSING} [{notes.index(value.reason) + 1}]"

    scale = results.scale
    ours_name = "this code [smoke]" if scale == "smoke" else "this code"
    if table.ours_as == "column":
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
            if table.ours_as == "column":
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
    if scale == "smoke":
        remarks.insert(0, SMOKE_WARNING)
        remarks.append(_standin_remark(table))
    return FilledTable(table, scale, header, flat, blocks, notes, remarks)


def _standin_remark(table: PaperTable) -> str:
    scenes: list[str] = []
    for cell in table.cells:
        if isinstance(cell, RunCell):
            data = cell.select["smoke"].get("data")
            name = next((s for s, v in SCENES.items() if v["smoke"] == data), None) if data else (
                SWEEP_SCENES.get(cell.sweep_at("smoke")))
            if name and name not in scenes:
                scenes.append(name)
    pairs = ", ".join(f"{SCENE_TITLES[s]} → {SCENES[s]['smoke']}" for s in scenes)
    return f"Synthetic stand-ins (paper scene → data config): {pairs}."


def _caption(filled: FilledTable) -> str:
    t = filled.table
    return f"Table {t.number} of the paper ({t.label}): {t.title}"


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


def to_markdown(filled: FilledTable) -> str:
    """The table as GitHub Markdown: a heading, the table, then notes."""
    lead = [""] if filled.has_group_column else []
    out = [f"### {_caption(filled)}", ""]
    if filled.scale == "smoke":
        out += [f"> **{SMOKE_WARNING.split(':')[0]}.**", ""]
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
    sweeps: Path, out: Path, scale: Scale, keys: Sequence[str] | None = None
) -> list[FilledTable]:
    """Write ``<out>/<key>.md``, ``<out>/<key>.tex`` per table and ``<out>/tables.md`` /
    ``tables.tex`` with all of them; return the filled tables."""
    results = SweepResults(Path(sweeps), scale)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    filled = [fill(TABLES[k], results) for k in (keys or list(TABLES))]
    md_all, tex_all = [_index_heading(scale)], []
    for f in filled:
        md, tex = to_markdown(f), to_latex(f)
        atomic_write(out / f"{f.table.key}.md", md)
        atomic_write(out / f"{f.table.key}.tex", tex)
        md_all.append(md)
        tex_all.append(tex)
    atomic_write(out / "tables.md", "\n".join(md_all))
    atomic_write(out / "tables.tex", "\n".join(tex_all))
    return filled


def _index_heading(scale: Scale) -> str:
    if scale == "smoke":
        return ("# RobustLoc tables: smoke scale\n\n"
                f"> **{SMOKE_WARNING}**\n")
    return "# RobustLoc tables: paper scale\n\nThe paper's numbers beside this code's.\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``robustloc-tables --sweeps DIR --out DIR [--scale smoke|paper] [--table KEY ...]``."""
    parser = argparse.ArgumentParser(
        prog="robustloc-tables",
        description="Write the paper's tables (Markdown + LaTeX) with this code's numbers from "
        "finished sweeps beside the published ones.",
    )
    parser.add_argument("--sweeps", type=Path, required=True,
                        help="folder holding one output folder per sweep (e.g. sweeps/smoke)")
    parser.add_argument("--out", type=Path, required=True, help="folder to write the tables to")
    parser.add_argument("--scale", choices=SCALES, default=os.environ.get("SCALE", "smoke"),
                        help="which sweeps' runs to read (default: $SCALE, else smoke)")
    parser.add_argument("--table", action="append", choices=list(TABLES), dest="tables",
                        help="only this table (repeatable; default: all)")
    args = parser.parse_args(argv)
    if args.scale not in SCALES:
        parser.error(f"SCALE={args.scale!r}: expected one of {', '.join(SCALES)}")
    if not args.sweeps.is_dir():
        parser.error(f"--sweeps {args.sweeps}: no such folder")
    filled = write_tables(args.sweeps, args.out, args.scale, args.tables)
    if args.scale == "smoke":
        print(f"NOTE: {SMOKE_WARNING}")
    for f in filled:
        total = len(f.table.cells)
        print(f"Table {f.table.number} {f.table.key:<15} {f.filled}/{total} cells filled "
              f"-> {args.out / (f.table.key + '.md')}")
    print(f"All tables: {args.out / 'tables.md'}, {args.out / 'tables.tex'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
