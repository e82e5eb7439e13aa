"""The paper's tables as data: their layout, the published numbers, and where ours come from.

Each of the six result tables of RobustLoc (AAAI 2023) is a :class:`PaperTable`: its rows and
columns in the paper's layout with the published numbers typed in from the paper's LaTeX source
(each table cites its number and ``\\label``), and, for the cells this code reproduces, a
:class:`RunCell` (or :class:`BenchCell`) saying which sweep run holds our number.

Numbers: translation errors in metres, rotation errors in degrees; a paper cell ``"t / r"`` is
translation / rotation as in the paper; ``"-"`` is the paper's "no data provided".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

Scale = Literal["smoke", "cpu", "paper"]
#: ``smoke``: a few steps, proves the machinery runs; ``cpu``: the CPU evidence scale (procedural
#: synthetic scenes, fixed steps, seeds); ``paper``: the paper's settings on the real data.
SCALES: tuple[Scale, ...] = ("smoke", "cpu", "paper")

#: Seeds of every cell at the scales that repeat runs (``seed`` becomes a sweep dimension there):
#: five at cpu, what a paired test at 5% with 80% power needs for the paper's main comparisons
#: at the spread observed there (docs/results/cpu/README.md); the sweeps of :data:`SWEEP_SEEDS`
#: take their own.
SEEDS: dict[Scale, tuple[str, ...]] = {"smoke": (), "cpu": ("0", "1", "2", "3", "4"),
                                       "paper": ()}
_THREE = {"cpu": ("0", "1", "2")}
#: Sweeps with their own seeds: the diagnosis design shares 8 seeds between its variants; the
#: noisy-training column, Table 6 and the baselines on the other scenes take three. Table 5's
#: sweeps (graph, rotation, and robotcar / 4seasons for its complete-graph and log-quaternion
#: rows) take the default five: at three seeds its two largest effects gave uncorrected p ~0.1.
SWEEP_SEEDS: dict[str, dict[Scale, tuple[str, ...]]] = {
    "diagnosis": {"cpu": tuple(str(s) for s in range(8))},
    **{sweep: _THREE for sweep in ("perturbed_noisy", "frames", "baselines")},
}

#: Paper scene -> Hydra data config name, per scale. The smoke-scale names are synthetic
#: stand-ins, all different so that no two cells of the tables are one experiment (the split
#: variants ``synth_robotcar_within``, ``synth_loop_a/_b`` and the perturbed scenes are configs in
#: ``experiments/data``; the sweep configs under ``experiments/sweep/smoke`` use the same names).
#: The cpu scale uses the smoke scale's stand-ins, rendered larger and longer, except for Loop
#: (cross-day) and its perturbed copies: the procedural synth_robotcar's test traversals (another
#: day's light and weather) are beyond what its few hundred steps learn (docs/tables.md), so
#: there it is synth_loop (and Full, synth_robotcar).
_STANDINS: dict[str, tuple[str, str]] = {
    "loop_cross": ("robotcar_loop_cross_day", "synth_robotcar"),
    "loop_within": ("robotcar_loop_within_day", "synth_robotcar_within"),
    "full": ("robotcar_full", "synth_loop"),
    "business_campus": ("4seasons_business_campus", "synth_loop_a"),
    "neighborhood": ("4seasons_neighborhood", "synth_loop_b"),
    "old_town": ("4seasons_old_town", "synth_loop_hard"),
    "perturbed_medium": ("robotcar_perturbed_medium", "synth_robotcar_medium"),
    "perturbed_hard": ("robotcar_perturbed_hard", "synth_robotcar_hard"),
}
_CPU_STANDINS = {"loop_cross": "synth_loop", "full": "synth_robotcar",
                 "perturbed_medium": "synth_loop_perturbed_medium",
                 "perturbed_hard": "synth_loop_perturbed_hard"}
SCENES: dict[str, dict[Scale, str]] = {
    scene: {"paper": paper, "smoke": standin, "cpu": _CPU_STANDINS.get(scene, standin)}
    for scene, (paper, standin) in _STANDINS.items()
}

#: At the cpu scale each network of Loop (cross-day) is trained once, in the ``perturbed`` sweep,
#: and tested on the clean test traversals and on their perturbed copies (the training app's
#: ``extra_tests``, named by the perturbed data config); smoke and paper train a run per column.
LOOP_SWEEP: dict[Scale, str] = {"smoke": "robotcar", "cpu": "perturbed", "paper": "robotcar"}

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
METRIC_KEYS: dict[str, tuple[str, ...]] = {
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
    r_mean``, ``median``: ``t_median / r_median``, or one of them alone). A scale missing from
    ``select`` has no such cell (the table shows it blank there).
    """

    sweep: str | Mapping[str, str]
    select: Mapping[str, Mapping[str, str]]
    metric: Metric
    test: Mapping[str, str] | None = None

    def at(self, scale: Scale) -> bool:
        """Whether the cell exists at ``scale``."""
        return scale in self.select

    def sweep_at(self, scale: Scale) -> str:
        """The sweep that holds this cell at ``scale``."""
        return self.sweep if isinstance(self.sweep, str) else self.sweep[scale]

    def test_at(self, scale: Scale) -> str | None:
        """The extra test set (``results.json``'s ``extra_tests`` key) that holds this cell at
        ``scale``, or None for the run's own test."""
        return (self.test or {}).get(scale)


@dataclass(frozen=True)
class BenchCell:
    """Our speed (iterations per second) at ``n_frames`` from ``<sweeps>/<sweep>/benchmark.json``.

    That file (written by ``robustloc.paper.reproduce`` from ``benchmarks/bench_network.py`` on the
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
    ours (the ablation and graph tables, whose rows are all ours); ``"only"``: a table of this
    code's alone (``number`` 0: not in the paper), its rows our numbers.

    ``pairs``: comparisons (row label, reference label) beyond the ones the paper makes
    (:func:`robustloc.paper.render.comparison_pairs`); ``primary``: the declared primary family,
    (row, reference, value columns) whose differences (every number of those cells) are
    corrected together with Holm's method, every other comparison being exploratory;
    ``added_columns``: leading value columns that the paper's table does not have (their
    published numbers come from another of its tables); ``scales``: where the table exists.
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
    pairs: tuple[tuple[str, str], ...] = ()
    primary: tuple[tuple[str, str, tuple[str, ...]], ...] = ()
    added_columns: int = 0
    scales: tuple[Scale, ...] = SCALES

    @property
    def cells(self) -> list[Cell]:
        """Every cell of ours in the table, in reading order."""
        return [c for s in self.sections for r in s.rows for c in (r.ours or ()) if c is not None]

    def cells_at(self, scale: Scale) -> list[Cell]:
        """The cells of :attr:`cells` that exist at ``scale`` (none where the table does not)."""
        if scale not in self.scales:
            return []
        return [c for c in self.cells if not isinstance(c, RunCell) or c.at(scale)]


def _same(value: str, key: str = "data") -> dict[str, dict[str, str]]:
    return {scale: {key: value} for scale in SCALES}


def _scene(scene: str) -> dict[str, dict[str, str]]:
    return {scale: {"data": SCENES[scene][scale]} for scale in SCALES}


#: Where each column of Tables 1-3 comes from: (sweep per scale, paper scene of the trained data
#: per scale, extra test set per scale).
_Column = tuple[Mapping[str, str], Mapping[str, str], Mapping[str, str]]


def _column(sweep: str, scene: str) -> _Column:
    return ({sc: sweep for sc in SCALES}, {sc: scene for sc in SCALES}, {})


def _perturbed_column(scene: str, sweep: str = "perturbed") -> _Column:
    """A Table 3 column: trained on the perturbed scene's config at smoke and paper scale; at
    cpu trained on the clean Loop (cross-day) traversals and tested on the perturbed copies."""
    return ({sc: sweep for sc in SCALES},
            {"smoke": scene, "paper": scene, "cpu": "loop_cross"},
            {"cpu": SCENES[scene]["cpu"]})


_LOOP_CROSS: _Column = (LOOP_SWEEP, {sc: "loop_cross" for sc in SCALES}, {})


def _cells(columns: Sequence[_Column], model: Mapping[str, str] | None = None) -> tuple:
    """Mean and median cells of each column, for RobustLoc (``model`` None) or a baseline
    (``model``: the overrides that select it, e.g. ``{"model": "mapnet", "data.n_frames":
    "3"}``; its runs live in the ``baselines`` sweep where RobustLoc's live in a table's)."""
    out = []
    for sweeps, scenes, tests in columns:
        sweep = dict(sweeps)
        if model is not None:
            sweep = {sc: "baselines" if name in ("robotcar", "4seasons") else name
                     for sc, name in sweep.items()}
        select = {sc: {"data": SCENES[scenes[sc]][sc], **(model or {})} for sc in SCALES}
        for metric in ("mean", "median"):
            out.append(RunCell(sweep, select, metric, dict(tests) or None))
    return tuple(out)


#: The baselines trained here, by the row label the paper gives them: the overrides that select
#: each (``conf/model/<name>.yaml``; single-frame networks on 1-frame windows, the windowed ones
#: on 3-frame windows as in MapNet's paper). LsG has no implementation here (docs/baselines.md).
BASELINES: dict[str, dict[str, str]] = {
    "GeoPoseNet": {"model": "geoposenet", "data.n_frames": "1"},
    "MapNet": {"model": "mapnet", "data.n_frames": "3"},
    "GNNMapNet": {"model": "gnnmapnet", "data.n_frames": "3"},
    "AtLoc": {"model": "atloc", "data.n_frames": "1"},
    "AtLoc+": {"model": "atloc_plus", "data.n_frames": "3"},
    "IRPNet": {"model": "irpnet", "data.n_frames": "1"},
    "CoordiNet": {"model": "coordinet", "data.n_frames": "1"},
}


def _baseline_row(label: str, columns: Sequence[_Column], *paper: str) -> Row:
    return Row(label, paper, ours=_cells(columns, BASELINES[label]),
               ours_label=f"{label} (this code)")


def _versus_baselines(labels: Sequence[str], groups: Sequence[str]
                      ) -> tuple[tuple[str, str, tuple[str, ...]], ...]:
    """The primary family of Tables 1 and 2: RobustLoc against each baseline, median errors."""
    return tuple(("RobustLoc (ours)", label, tuple(f"{g} Median" for g in groups))
                 for label in labels)


_T1 = (_LOOP_CROSS, _column("robotcar", "loop_within"), _column("robotcar", "full"))
_T2 = (_column("4seasons", "business_campus"), _column("4seasons", "neighborhood"),
      _column("4seasons", "old_town"))
_T3 = (_perturbed_column("perturbed_medium"), _perturbed_column("perturbed_hard"),
      _perturbed_column("perturbed_hard", "perturbed_noisy"))

OURS_LABEL = "RobustLoc (this code)"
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
    primary=_versus_baselines(("GeoPoseNet", "MapNet", "AtLoc", "AtLoc+", "CoordiNet"),
                              ("Loop (cross-day)", "Loop (within-day)", "Full")),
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
                _baseline_row("GeoPoseNet", _T1,
                              "27.05 / 18.54", "6.34 / 2.06", "-",
                              "-", "125.6 / 27.1", "107.6 / 22.5"),
                _baseline_row("MapNet", _T1,
                              "9.30 / 3.71", "5.35 / 1.61", "-",
                              "-", "41.4 / 12.5", "17.94 / 6.68"),
                Row("LsG", ("9.08 / 3.43", "-", "-", "-", "31.65 / 4.51", "-")),
                _baseline_row("AtLoc", _T1,
                              "8.74 / 4.63", "5.37 / 2.12", "-",
                              "-", "29.6 / 12.4", "11.1 / 5.28"),
                _baseline_row("AtLoc+", _T1,
                              "7.53 / 3.61", "4.06 / 1.98", "-",
                              "-", "21.0 / 6.15", "6.40 / 1.50"),
                _baseline_row("CoordiNet", _T1,
                              "-", "-", "4.06 / 1.44",
                              "2.42 / 0.88", "14.96 / 5.74", "3.55 / 1.14"),
                Row(
                    "RobustLoc (ours)",
                    ("4.68 / 2.67", "3.70 / 1.50", "2.49 / 1.40", "1.97 / 0.84", "9.37 / 2.47",
                     "5.93 / 1.06"),
                    ours=_cells(_T1),
                    ours_label=OURS_LABEL,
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
    primary=_versus_baselines(("GeoPoseNet", "MapNet", "GNNMapNet", "AtLoc", "AtLoc+", "IRPNet",
                               "CoordiNet"),
                              ("Business Campus", "Neighborhood", "Old Town")),
    sections=(
        Section(
            rows=(
                _baseline_row("GeoPoseNet", _T2,
                              "11.04 / 5.78", "5.93 / 2.03", "2.87 / 1.30",
                              "1.92 / 0.88", "64.81 / 6.67", "15.03 / 1.57"),
                _baseline_row("MapNet", _T2,
                              "10.35 / 3.78", "5.66 / 1.83", "2.81 / 1.05",
                              "1.89 / 0.92", "46.56 / 7.14", "16.52 / 2.12"),
                _baseline_row("GNNMapNet", _T2,
                              "7.69 / 4.34", "5.52 / 2.16", "3.02 / 2.92",
                              "2.14 / 1.45", "41.54 / 7.30", "19.23 / 3.26"),
                _baseline_row("AtLoc", _T2,
                              "11.53 / 4.84", "5.81 / 1.50", "2.80 / 1.16",
                              "1.83 / 0.93", "84.17 / 7.81", "17.10 / 1.73"),
                _baseline_row("AtLoc+", _T2,
                              "13.70 / 6.41", "5.58 / 1.94", "2.33 / 1.39",
                              "1.61 / 0.88", "68.40 / 5.51", "14.52 / 1.69"),
                _baseline_row("IRPNet", _T2,
                              "10.95 / 5.38", "5.91 / 1.82", "3.17 / 2.85",
                              "1.98 / 0.90", "55.86 / 6.97", "17.33 / 3.11"),
                _baseline_row("CoordiNet", _T2,
                              "11.52 / 3.44", "6.44 / 1.38", "1.72 / 0.86",
                              "1.37 / 0.69", "43.68 / 3.58", "11.83 / 1.36"),
                Row(
                    "RobustLoc (ours)",
                    ("4.28 / 2.04", "2.55 / 1.50", "1.36 / 0.83", "1.00 / 0.65", "21.65 / 2.41",
                     "5.52 / 1.05"),
                    ours=_cells(_T2),
                    ours_label=OURS_LABEL,
                ),
            )
        ),
    ),
)

_T3_CLEAN = (_LOOP_CROSS, *_T3)
BASE_LABEL = "RobustLoc base model"
#: Table 3's median columns, where its primary comparisons are made.
_T3_PRIMARY = ("Medium Median", "Hard Median")


def _clean_paper(label: str) -> tuple[str, str]:
    """The paper's Loop (cross-day) mean and median of ``label`` (its Table 1), ``-`` where
    Table 1 has no such row: the published numbers of Table 3's added Clean columns."""
    for section in ROBOTCAR.sections:
        for row in section.rows:
            if row.label == label:
                return row.paper[0], row.paper[1]
    return "-", "-"


def _perturbed_row(label: str, *paper: str) -> Row:
    return Row(label, (*_clean_paper(label), *paper), ours=_cells(_T3_CLEAN, BASELINES[label]),
               ours_label=f"{label} (this code)")


def _retrieval_row(label: str, oracle: str) -> Row:
    """Retrieval (``oracle`` "false": the pose of the nearest training frame by the trunk
    descriptor of the RobustLoc run of the same column and seed) or oracle retrieval ("true")
    on Table 3's Clean (cpu scale only: there the Medium and Hard runs test the clean
    traversals too), Medium and Hard columns, from the ``retrieval`` sweep; not in the paper."""
    clean = {"cpu": {"data": SCENES["loop_cross"]["cpu"], "retrieval.oracle": oracle}}
    cells: list[RunCell | None] = [RunCell("retrieval", clean, m) for m in ("mean", "median")]
    for _, scenes, tests in _T3[:2]:
        select = {sc: {"data": SCENES[scenes[sc]][sc], "retrieval.oracle": oracle}
                  for sc in SCALES}
        cells += [RunCell("retrieval", select, metric, dict(tests) or None)
                  for metric in ("mean", "median")]
    return Row(label, ("",) * 8, ours=(*cells, None, None), ours_label=f"{label} (this code)")


PERTURBED = PaperTable(
    key="perturbed",
    number=3,
    label="tab:noisy robotcar",
    title="Median and mean translation/rotation estimation error (m/°) on the Perturbed RobotCar "
    "dataset.",
    stub="Model",
    groups=(("Clean", 2), ("Medium", 2), ("Hard", 2), ("Hard (+ noisy training)", 2)),
    columns=("Mean", "Median") * 4,
    ours_as="row",
    wide=True,
    added_columns=2,
    pairs=((BASE_LABEL, "GeoPoseNet"),),
    primary=(("RobustLoc (ours)", "GeoPoseNet", _T3_PRIMARY),
             (BASE_LABEL, "GeoPoseNet", _T3_PRIMARY),
             ("RobustLoc (ours)", BASE_LABEL, _T3_PRIMARY)),
    notes=("The Clean columns are not in the paper's Table 3: the same networks on the clean "
           "Loop (cross-day) test traversals, beside the paper's Table 1 numbers ('-' where its "
           "Table 1 has no such row).",
           f"'{BASE_LABEL}' is not in the paper's Table 3: RobustLoc with ablation=base (no "
           "graph, no diffusion, the plain decoder; the first row of Table 4) on the same "
           "windows and loss, the control that separates the paper's modules from the rest of "
           "the network.",
           "Retrieval and oracle retrieval are not in the paper: the field's sanity check "
           "(Sattler et al., CVPR 2019), the pose of the training frame nearest by a trunk "
           "descriptor (of the RobustLoc run of the same column and seed) or by true position "
           "(the best any retrieval can do with this training coverage); "
           "robustloc.training.retrieval.",),
    sections=(
        Section(
            rows=(
                _perturbed_row("GeoPoseNet",
                               "20.47 / 8.76", "8.70 / 2.30", "41.71 / 17.63",
                               "14.02 / 3.13", "24.03 / 11.14", "7.14 / 1.70"),
                _perturbed_row("MapNet",
                               "17.93 / 7.01", "6.89 / 2.00", "49.36 / 20.01",
                               "18.37 / 2.58", "21.22 / 8.38", "6.38 / 1.97"),
                _perturbed_row("GNNMapNet",
                               "16.17 / 7.24", "8.02 / 2.35", "73.97 / 35.57",
                               "61.47 / 19.73", "14.55 / 7.62", "6.69 / 1.57"),
                _perturbed_row("AtLoc",
                               "19.92 / 7.25", "7.26 / 1.74", "52.56 / 23.46",
                               "15.01 / 3.17", "23.48 / 11.43", "7.42 / 2.38"),
                _perturbed_row("AtLoc+",
                               "17.68 / 7.48", "6.19 / 1.80", "37.92 / 18.65",
                               "12.17 / 2.93", "22.61 / 11.23", "6.21 / 1.83"),
                _perturbed_row("IRPNet",
                               "16.35 / 7.56", "8.71 / 2.28", "45.72 / 21.84",
                               "17.99 / 3.50", "24.73 / 11.20", "6.73 / 1.82"),
                _perturbed_row("CoordiNet",
                               "17.67 / 6.66", "7.63 / 1.79", "44.11 / 16.42",
                               "17.21 / 2.70", "24.06 / 12.27", "6.25 / 1.61"),
                Row(
                    "RobustLoc (ours)",
                    (*_clean_paper("RobustLoc (ours)"),
                     "8.12 / 3.83", "5.34 / 1.53", "27.75 / 9.70", "11.59 / 2.64", "10.06 / 4.95",
                     "5.18 / 1.43"),
                    ours=_cells(_T3_CLEAN),
                    ours_label=OURS_LABEL,
                ),
                Row(BASE_LABEL, ("",) * 8, ours=_cells(_T3_CLEAN, {"ablation": "base"}),
                    ours_label=f"{BASE_LABEL} (this code)"),
                _retrieval_row("Retrieval", "false"),
                _retrieval_row("Oracle retrieval", "true"),
            )
        ),
    ),
)


def _ablation(select: Mapping[str, Mapping[str, str]], sweep: str = "ablation") -> tuple:
    return (RunCell(sweep, select, "mean"),)


#: The paper's model on Loop (cross-day) is one configuration wherever it appears.
_FULL_MODEL = (RunCell(LOOP_SWEEP, _scene("loop_cross"), "mean"),)

#: The base model: at the cpu scale the run of Table 3's base-model control (the same training,
#: also tested on the perturbed copies), elsewhere the ablation sweep's.
_BASE_MODEL = (RunCell({sc: LOOP_SWEEP[sc] if sc == "cpu" else "ablation" for sc in SCALES},
                       {sc: {"data": SCENES["loop_cross"][sc], "ablation": "base"} if sc == "cpu"
                        else {"ablation": "base"} for sc in SCALES}, "mean"),)

#: The augmentation that the full model trains with at each scale: the paper's 'more', but
#: 'less' at the cpu scale (its few hundred steps from scratch learn no translation with 'more';
#: docs/tables.md). The other augmentation is the ablation_augmentation sweep's run.
FULL_AUGMENTATION: dict[Scale, str] = {"smoke": "more", "cpu": "less", "paper": "more"}


def _augmentation_cell(name: str) -> RunCell:
    full = {sc for sc in SCALES if FULL_AUGMENTATION[sc] == name}
    return RunCell(
        {sc: LOOP_SWEEP[sc] if sc in full else "ablation_augmentation" for sc in SCALES},
        {sc: {"data": SCENES["loop_cross"][sc]} if sc in full else {"augmentation": name}
         for sc in SCALES},
        "mean")


_AUGMENTATION = {name: _augmentation_cell(name) for name in ("more", "less")}

ABLATION = PaperTable(
    key="ablation",
    number=4,
    label="tab:ablation study",
    title="Ablation study, diffusion design, and augmentation design comparison on the Oxford "
    "RobotCar dataset.",
    stub="Method",
    columns=("Mean Error (m/°) on Loop (c.)",),
    ours_as="column",
    pairs=(("+ multi-level decoding", "base model"),),
    primary=(("+ multi-level decoding", "base model", ("Mean Error (m/°) on Loop (c.)",)),),
    sections=(
        Section(
            rows=(
                Row("base model", ("8.38 / 4.29",), _BASE_MODEL),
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
                Row("more augmentation", ("4.68 / 2.67",), (_AUGMENTATION["more"],)),
                Row("less augmentation", ("5.32 / 3.17",), (_AUGMENTATION["less"],)),
            )
        ),
    ),
    notes=("'+ multi-level decoding', 'diffusion at stage 4' and 'more augmentation' are the "
           "full model on Loop (cross-day), as in Table 1 (the paper gives all four 4.68 / 2.67): "
           "here they are that one run of Table 1. At the cpu scale the full model trains with "
           "less augmentation, so 'less augmentation' is that run and 'more augmentation' the "
           "ablation_augmentation sweep's. At the cpu scale the base model is the run of "
           "Table 3's base-model control.",),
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
    pairs=(("complete graph", "grid graph"), ("log (quaternion)", "quaternion"),
           ("log (quaternion)", "Lie group")),
    primary=tuple((row, ref, ("Mean Error (m/°) on Full",)) for row, ref in (
        ("complete graph", "grid graph"), ("complete graph", "self-cross graph"),
        ("log (quaternion)", "quaternion"), ("log (quaternion)", "Lie group"),
        ("log (quaternion)", "rotation matrix"))),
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
TABLE_FRAMES: dict[Scale, int] = {"paper": 9, "smoke": 3, "cpu": 3}


def _frames_cell(n: int) -> RunCell:
    """Table 6's error at ``n`` frames: Table 1's Loop (cross-day) run at the scale whose other
    tables use ``n`` frames, else the frames sweep's run."""
    sweep = {sc: LOOP_SWEEP[sc] if n == TABLE_FRAMES[sc] else "frames" for sc in SCALES}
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

#: The variants of the diagnosis design: label -> the overrides that select them.
DIAGNOSIS_VARIANTS: dict[str, dict[str, str]] = {
    "base model": {"ablation": "base"},
    "full model": {"ablation": "full"},
    "full model, scaled attention": {"ablation": "full", "model.scaled_attention": "true"},
}
DIAGNOSIS_STEPS = ("400", "1600")


def _diagnosis_label(variant: str, steps: str) -> str:
    return f"{variant}, {steps} steps"


def _diagnosis_row(variant: str, steps: str) -> Row:
    select = {"cpu": {**DIAGNOSIS_VARIANTS[variant], "trainer.max_steps": steps}}
    return Row(_diagnosis_label(variant, steps), ("", ""),
               ours=tuple(RunCell("diagnosis", select, m) for m in ("mean", "median")))


def _diagnosis_pairs() -> tuple[tuple[str, str], ...]:
    full, base, scaled = "full model", "base model", "full model, scaled attention"
    pairs = []
    for steps in DIAGNOSIS_STEPS:
        for row, ref in ((full, base), (scaled, full), (scaled, base)):
            pairs.append((_diagnosis_label(row, steps), _diagnosis_label(ref, steps)))
    for variant in DIAGNOSIS_VARIANTS:
        pairs.append((_diagnosis_label(variant, DIAGNOSIS_STEPS[1]),
                      _diagnosis_label(variant, DIAGNOSIS_STEPS[0])))
    return tuple(pairs)


DIAGNOSIS = PaperTable(
    key="diagnosis",
    number=0,
    label="",
    title="Why the full model loses to its base model at the cpu scale: {base, full, full with "
    "scaled attention} x {400, 1600 steps}, 8 shared seeds, on Loop (cross-day).",
    stub="Variant",
    columns=("Mean Error (m/°)", "Median Error (m/°)"),
    ours_as="only",
    scales=("cpu",),
    pairs=_diagnosis_pairs(),
    primary=tuple((_diagnosis_label(row, steps), _diagnosis_label(ref, steps),
                   ("Median Error (m/°)",))
                  for steps in DIAGNOSIS_STEPS
                  for row, ref in (("full model", "base model"),
                                   ("full model, scaled attention", "full model"))),
    sections=(Section(rows=tuple(_diagnosis_row(v, n) for n in DIAGNOSIS_STEPS
                                 for v in DIAGNOSIS_VARIANTS)),),
    notes=("Not a table of the paper. 'scaled attention': model.scaled_attention=true, the "
           "1 / sqrt(C / K) scale of the dot products that the paper's equation leaves out. "
           "Every run logs its attention entropy and self-weight during training "
           "(metrics.csv, robustloc.training.callbacks.AttentionStats).",),
)

#: The tables in the paper's order (then this code's own), by key.
TABLES: dict[str, PaperTable] = {
    t.key: t for t in (ROBOTCAR, FOURSEASONS, PERTURBED, ABLATION, GRAPH_ROTATION, FRAMES,
                       DIAGNOSIS)
}

#: The paper scene of each sweep whose config fixes the scene (the cells do not select on data).
SWEEP_SCENES: dict[str, str] = {
    "ablation": "loop_cross",
    "ablation_diffusion": "loop_cross",
    "ablation_augmentation": "loop_cross",
    "graph": "full",
    "rotation": "business_campus",
    "frames": "loop_cross",
    "diagnosis": "loop_cross",
}
