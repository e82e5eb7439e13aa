"""The table writer: published numbers against the paper's tex, and Markdown / LaTeX from a
fixture folder of sweep results (ok, failed, unfinished, corrupt and missing cells)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml

from robustloc.paper import sweeps
from robustloc.paper.published import TABLES
from robustloc.paper.render import fill, to_latex, to_markdown
from robustloc.paper.sweeps import SweepResults
from robustloc.paper.tables import main
from tests.helpers import errors, write_run

# ---------------------------------------------------------------------------------------------
# Fixture: run folders as Hydra's multirun writes them


@pytest.fixture
def ablation_sweeps(tmp_path: Path) -> Path:
    sweeps = tmp_path / "sweeps"
    write_run(sweeps, "ablation", {"ablation": "base"}, scale="paper", test=errors(9.0, 5.0))
    # A newer ok run of the same cell wins over an older failed one, whatever their folders.
    write_run(sweeps, "ablation", {"ablation": "plus_feature_graph"}, scale="paper",
              status="failed", error="old failure", mtime=1_000.0, subdir="old")
    write_run(sweeps, "ablation", {"ablation": "plus_feature_graph"}, scale="paper",
              test=errors(7.5, 4.254), mtime=2_000.0)
    write_run(sweeps, "ablation", {"ablation": "plus_vector_graph"}, scale="paper",
              status="failed",
              error="Traceback (most recent call last):\n  File x\nRuntimeError: loss is NaN")
    write_run(sweeps, "ablation", {"ablation": "plus_diffusion"}, scale="paper", finished=False)
    write_run(sweeps, "ablation", {"ablation": "plus_branched_decoder"}, scale="paper",
              raw="{trunc")
    write_run(sweeps, "robotcar", {"data": "robotcar_loop_cross_day"}, scale="paper",
              test=errors(4.7, 2.7))
    write_run(sweeps, "ablation", {"ablation": "multi_layer_concat"}, scale="paper",
              test=errors(5.806, 3.2649))
    write_run(sweeps, "ablation_diffusion", {"diffusion_stage": "stage3"}, scale="paper",
              test=errors(5.12, 3.456))
    # A smoke-scale run of the missing paper cell must not be taken for it.
    write_run(sweeps, "ablation_diffusion", {"diffusion_stage": "stage34"}, scale="smoke",
              test=errors(0.1, 0.1))
    return sweeps


ABLATION_MD = """\
### Table 4 of the paper (tab:ablation study): Ablation study, diffusion design, and augmentation design comparison on the Oxford RobotCar dataset.

| Method | Mean Error (m/°) on Loop (c.) (paper) | Mean Error (m/°) on Loop (c.) (this code) |
|---|---|---|
| base model | 8.38 / 4.29 | 9.00 / 5.00 |
| + feature map graph | 7.01 / 3.86 | 7.50 / 4.25 |
| + vector embedding graph | 6.24 / 3.21 | n/a [1] |
| + diffusion | 5.53 / 2.95 | n/a [2] |
| + branched decoder | 5.14 / 2.79 | n/a [3] |
| + multi-level decoding | 4.68 / 2.67 | 4.70 / 2.70 |
| diffusion at stage 3 | 5.27 / 2.90 | 5.12 / 3.46 |
| diffusion at stage 3,4 | 4.86 / 3.18 | n/a [4] |
| diffusion at stage 4 | 4.68 / 2.67 | 4.70 / 2.70 |
| multi-layer concatenation | 5.80 / 3.26 | 5.81 / 3.26 |
| more augmentation | 4.68 / 2.67 | 4.70 / 2.70 |
| less augmentation | 5.32 / 3.17 | n/a [5] |

- '+ multi-level decoding', 'diffusion at stage 4' and 'more augmentation' are the full model on Loop (cross-day), as in Table 1 (the paper gives all four 4.68 / 2.67): here they are that one run of Table 1. At the cpu scale the full model trains with less augmentation, so 'less augmentation' is that run and 'more augmentation' the ablation_augmentation sweep's. At the cpu scale the base model is the run of Table 3's base-model control.
- [1] run failed: RuntimeError: loss is NaN (ablation/ablation=plus_vector_graph)
- [2] run did not finish: no results.json (ablation/ablation=plus_diffusion)
- [3] run unreadable: results.json is not valid JSON (Expecting property name enclosed in double quotes: line 1 column 2 (char 1)) (ablation/ablation=plus_branched_decoder)
- [4] not run: no run of sweep paper/ablation_diffusion with diffusion_stage=stage34 in ablation_diffusion/
- [5] not run: ablation_augmentation/ does not exist (sweep paper/ablation_augmentation has not been run)
"""  # noqa: E501


def test_ablation_markdown_with_failed_unfinished_corrupt_and_missing_cells(ablation_sweeps):
    filled = fill(TABLES["ablation"], SweepResults(ablation_sweeps, "paper"))
    assert to_markdown(filled) == ABLATION_MD
    assert (filled.filled, filled.missing) == (7, 5)


FRAMES_MD = """\
### Table 6 of the paper (tab:additional insight): The performance using different numbers of frames on the Oxford RobotCar Loop (cross-day).

> **Synthetic smoke-scale numbers, not a reproduction.**

| #frames | 3 | 5 | 7 | 9 | 11 |
|---|---|---|---|---|---|
| Speed (iters/s) | 56 | 55 | 53 | 52 | 50 |
| Speed (iters/s), this code [smoke] | 61.2 | 40 | 33.3 | 25 | n/a [1] |
| Mean Error (m) | 5.28 | 5.09 | 4.96 | 4.68 | 4.72 |
| Mean Error (m), this code [smoke] | 3.14 | 2.72 | n/a [2] | 1.00 | n/a [3] |

- Synthetic smoke-scale numbers, not a reproduction: the 'this code' numbers come from tiny models trained for a few steps on synthetic stand-in scenes. They show that the sweep machinery runs end to end and are not comparable with the paper's numbers.
- The column of the frame count that every other table uses (9 in the paper, where it reads 4.68 m as in Table 1; 3 at smoke scale) is Table 1's Loop (cross-day) run.
- Speed of this code: iterations (one window, batch 1) per second of benchmarks/bench_network.py on cpu, 2 threads (python benchmarks/bench_network.py --json x).
- Synthetic stand-ins (paper scene → data config): Loop (cross-day) → synth_robotcar.
- [1] benchmark has no speed for 11 frames (frames/benchmark.json)
- [2] run failed: ValueError: n_frames=7 needs 7 frames (frames/data.n_frames=7)
- [3] not run: no run of sweep smoke/frames with data.n_frames=11 in frames/
"""  # noqa: E501


def test_frames_markdown_at_smoke_scale_says_it_is_not_a_reproduction(tmp_path):
    sweeps = tmp_path / "sweeps"
    for n, t in ((5, 2.718), (9, 1.0)):
        write_run(sweeps, "frames", {"data.n_frames": str(n)}, test=errors(t, 1.0))
    # At smoke scale the 3-frame column is Table 1's run (every other table uses 3 frames there).
    write_run(sweeps, "robotcar", {"data": "synth_robotcar"}, test=errors(3.14159, 1.0))
    write_run(sweeps, "frames", {"data.n_frames": "7"}, status="failed",
              error="ValueError: n_frames=7 needs 7 frames\nmore detail")
    bench = {"status": "ok", "error": None, "device": "cpu, 2 threads",
             "command": "python benchmarks/bench_network.py --json x",
             "iters_per_s": {"3": 61.23, "5": 40, "7": 33.33, "9": 25.0}}
    (sweeps / "frames" / "benchmark.json").write_text(json.dumps(bench))
    filled = fill(TABLES["frames"], SweepResults(sweeps, "smoke"))
    assert to_markdown(filled) == FRAMES_MD


def test_robotcar_keeps_the_baselines_and_adds_our_row_after_the_papers(tmp_path):
    sweeps = tmp_path / "sweeps"
    write_run(sweeps, "robotcar", {"data": "synth_robotcar"}, test=errors(1.234, 3.21, 0.5, 1))
    write_run(sweeps, "robotcar", {"data": "synth_loop"}, status="failed", error="OOM")
    md = to_markdown(fill(TABLES["robotcar"], SweepResults(sweeps, "smoke"))).splitlines()
    i = md.index("|  | RobustLoc (ours) | 4.68 / 2.67 | 3.70 / 1.50 | 2.49 / 1.40 | 1.97 / 0.84 "
                 "| 9.37 / 2.47 | 5.93 / 1.06 |")
    ours = re.fullmatch(r"\|  \| RobustLoc \(this code\) \[smoke\] \| 1\.23 / 3\.21 "
                        r"\| 0\.50 / 1\.00 \| n/a \[(\d+)\] \| n/a \[\1\] "
                        r"\| n/a \[(\d+)\] \| n/a \[\2\] \|", md[i + 1])
    assert ours, md[i + 1]
    assert "| + Extra Data | GNNMapNet + post. | 7.96 / 2.56 | - | - | - | 17.35 / 3.47 | - |" in md
    assert "|  | MapNet+ | 8.17 / 2.62 | - | - | - | 30.3 / 7.8 |  |" in md
    assert (f"- [{ours[1]}] not run: no run of sweep smoke/robotcar with "
            "data=synth_robotcar_within in robotcar/") in md
    assert f"- [{ours[2]}] run failed: OOM (robotcar/data=synth_loop)" in md
    # Each baseline with a network here has a row of ours right after the paper's; LsG has none.
    g = md.index("| CPR Only | GeoPoseNet | 27.05 / 18.54 | 6.34 / 2.06 | - | - | 125.6 / 27.1 "
                 "| 107.6 / 22.5 |")
    assert md[g + 1].startswith("|  | GeoPoseNet (this code) [smoke] | n/a [")
    lsg = next(k for k, line in enumerate(md) if line.startswith("|  | LsG |"))
    assert not md[lsg + 1].startswith("|  | LsG (this code)")


def test_latex_is_booktabs_with_escaped_reasons_and_numbered_notes(tmp_path):
    sweeps = tmp_path / "sweeps"
    write_run(sweeps, "graph", {"graph": "grid"}, status="failed",
              error="KeyError: 'model.multi_layer_concat' 100% & $x_1 {y} #3 ~ ^")
    write_run(sweeps, "robotcar", {"data": "synth_loop"}, test=errors(9.37, 2.47))
    tex = to_latex(fill(TABLES["graph_rotation"], SweepResults(sweeps, "smoke")))
    lines = tex.splitlines()
    assert lines[2:6] == ["\\begin{table}[!htp]\\footnotesize", "\\centering",
                          "\\begin{tabular}{lcc}", "\\toprule"]
    assert " & \\multicolumn{2}{c}{Mean Error (m/$^\\circ$) on Full} \\\\" in lines
    assert "\\cmidrule(lr){2-3}" in lines
    assert "grid graph & 15.67 / 2.95 & n/a\\textsuperscript{1} \\\\" in lines
    assert "complete graph & 9.37 / 2.47 & 9.37 / 2.47 \\\\" in lines
    assert " & \\multicolumn{2}{c}{Mean Error ($^\\circ$) on Business Campus} \\\\" in lines
    assert ("\\textsuperscript{1}run failed: KeyError: 'model.multi\\_layer\\_concat' 100\\% \\& "
            "\\$x\\_1 \\{y\\} \\#3 \\textasciitilde{} \\textasciicircum{} (graph/graph=grid)\\\\"
            in lines)
    assert lines[-1] == "\\end{table}" and "\\label{tab:repro:graph_rotation}" in lines
    assert tex.count("\\midrule") == 3 and tex.count("\\bottomrule") == 1
    assert "Synthetic smoke-scale numbers, not a reproduction" in tex


def test_wide_tables_use_table_star_and_a_multirow_group_column(tmp_path):
    tex = to_latex(fill(TABLES["robotcar"], SweepResults(tmp_path, "paper")))
    assert "\\begin{table*}[!htp]\\footnotesize" in tex and tex.rstrip().endswith("\\end{table*}")
    assert "\\begin{tabular}{llcccccc}" in tex
    assert "\\multirow{5}{*}{+ Extra Data} & GNNMapNet + post. & 7.96 / 2.56" in tex
    cpr = next(s for s in TABLES["robotcar"].sections if s.group == "CPR Only")
    rows = len(cpr.rows) + sum(r.ours is not None for r in cpr.rows)
    assert rows == 13  # 7 published rows, ours after each of the 6 networks trained here
    assert f"\\multirow{{{rows}}}{{*}}{{CPR Only}} & GeoPoseNet" in tex
    assert "smoke" not in tex


def test_main_writes_every_table_and_says_smoke_is_not_a_reproduction(tmp_path, capsys):
    sweeps = tmp_path / "sweeps"
    write_run(sweeps, "4seasons", {"data": "synth_loop_a"}, test=errors(1.0, 2.5))
    out = tmp_path / "out"
    assert main(["--sweeps", str(sweeps), "--out", str(out), "--scale", "smoke"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("NOTE: Synthetic smoke-scale numbers, not a reproduction")
    assert "Table 5 graph_rotation  1/7 cells filled" in printed
    names = {p.name for p in out.iterdir()}
    smoke = [k for k, t in TABLES.items() if "smoke" in t.scales]
    assert "diagnosis" not in smoke  # a cpu-scale design
    assert names == {f"{k}.{ext}" for k in smoke for ext in ("md", "tex")} | {
        "tables.md", "tables.tex"}
    combined = (out / "tables.md").read_text()
    assert combined.startswith("# RobustLoc tables: smoke scale\n\n> **Synthetic smoke-scale")
    assert all((out / f"{k}.md").read_text() in combined for k in smoke)
    assert "| log (quaternion) | 2.04 | 2.50 |" in (out / "graph_rotation.md").read_text()
    # Each table says what wrote it, from which code, on which machine.
    provenance = re.search(r"- Written by `robustloc-tables --sweeps \S+ --out \S+ --scale smoke` "
                           r"at (commit [0-9a-f]+( \+ local changes)?|an unknown commit) on "
                           r".+, \d+ cores\.", (out / "ablation.md").read_text())
    assert provenance, (out / "ablation.md").read_text()[-600:]


def test_main_rejects_a_missing_sweeps_folder(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--sweeps", str(tmp_path / "nope"), "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    assert f"--sweeps {tmp_path / 'nope'}: no such folder" in capsys.readouterr().err


@pytest.mark.parametrize("garbage", [None, "notes.txt"])
def test_main_refuses_a_folder_without_runs_and_writes_nothing(tmp_path, capsys, garbage):
    sweeps = tmp_path / "sweeps"
    (sweeps / "some" / "folder").mkdir(parents=True)
    if garbage:
        (sweeps / "some" / garbage).write_text("not a run")
    with pytest.raises(SystemExit) as exc:
        main(["--sweeps", str(sweeps), "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    assert "no run folder in it" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_main_exits_1_when_no_cell_is_filled(tmp_path, capsys):
    sweeps = tmp_path / "sweeps"
    # Runs, but none of a cell at the smoke scale: a paper-scale run and a failed one.
    write_run(sweeps, "ablation", {"ablation": "base"}, scale="paper", test=errors(9.0, 5.0))
    write_run(sweeps, "ablation", {"ablation": "base"}, status="failed", error="boom",
              subdir="failed")
    assert main(["--sweeps", str(sweeps), "--out", str(tmp_path / "out"),
                 "--scale", "smoke"]) == 1
    assert "no cell filled" in capsys.readouterr().err
    assert (tmp_path / "out" / "tables.md").is_file()  # with the reasons, cell by cell


def _plain_job(folder: Path, overrides: list[str], test: dict) -> None:
    """A job folder of a plain ``robustloc-train -m`` (no sweep config): the ``.hydra`` files
    that Hydra writes, from composing the training config with ``overrides``."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from robustloc.training.configs import CONFIG_DIR

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
    (folder / ".hydra").mkdir(parents=True)
    hydra = {"hydra": {"runtime": {"choices": OmegaConf.to_container(cfg.hydra.runtime.choices)}}}
    (folder / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump(hydra))
    config = OmegaConf.to_container(cfg, resolve=False)
    del config["hydra"]
    (folder / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    (folder / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (folder / "results.json").write_text(json.dumps(
        {"status": "ok", "error": None, "overrides": overrides, "test": test}))


def test_a_plain_multirun_fills_the_cells_its_runs_configs_are(tmp_path, capsys):
    multirun = tmp_path / "multirun" / "2026-01-01" / "12-00-00"
    for job, (graph, t) in enumerate([("complete", 9.0), ("grid", 15.5), ("self_cross", 15.25)]):
        _plain_job(multirun / str(job), ["experiment=smoke", f"graph={graph}"],
                   errors(t, 2.5))
    # Another scene's run is another experiment: it fills no cell of synth_loop's.
    _plain_job(multirun / "3", ["experiment=smoke", "graph=grid", "data=synth_loop_hard"],
               errors(99.0, 9.0))
    out = tmp_path / "out"
    assert main(["--sweeps", str(multirun), "--out", str(out), "--scale", "smoke"]) == 0
    graph = (out / "graph_rotation.md").read_text()
    for row, value in [("grid graph", "15.50 / 2.50"), ("self-cross graph", "15.25 / 2.50"),
                       ("complete graph", "9.00 / 2.50")]:
        assert f"| {row} | " in graph and f"{value} (a run outside the sweeps)" in graph.split(
            f"| {row} | ")[1].splitlines()[0], row
    assert "99.00" not in (out / "tables.md").read_text()
    assert "Table 5 graph_rotation  3/7 cells filled" in capsys.readouterr().out


def test_reader_takes_overrides_from_results_json_without_a_hydra_folder(tmp_path):
    run = tmp_path / "robotcar" / "x"
    run.mkdir(parents=True)
    (run / "results.json").write_text(json.dumps({
        "status": "ok", "error": None, "overrides": ["data=synth_loop", "+sweep=smoke/robotcar"],
        "val": {}, "test": errors(2.0, 1.0, 1.5, 0.5), "best_ckpt": None}))
    results = SweepResults(tmp_path, "smoke")
    ours = next(r for s in TABLES["robotcar"].sections for r in s.rows
                if r.label == "RobustLoc (ours)")
    cell = ours.ours[5]  # Full, median
    assert results.value(cell) == "1.50 / 0.50"


def test_parse_override():
    assert sweeps.parse_override("+data.n_frames=3") == ("data.n_frames", "3")
    assert sweeps.parse_override("++a=b=c") == ("a", "b=c")
    # Hydra's sweeper records a swept false,true as False / True.
    assert sweeps.parse_override("retrieval.oracle=False") == ("retrieval.oracle", "false")
    assert sweeps.parse_override("name=Falsely") == ("name", "Falsely")
    with pytest.raises(ValueError, match="'graph' is not of the form key=value"):
        sweeps.parse_override("graph")


# ---------------------------------------------------------------------------------------------
# The published numbers, checked against the paper's tex


def _strip_tex(text: str) -> str:
    text = re.sub(r"\\multirow\{[^}]*\}\{[^}]*\}\{(\\rotatebox\{90\}\{[^}]*\}|[^}]*)\}", "", text)
    while True:
        new = re.sub(r"\\(?:textbf|underlinecloser|underline|bf|emph)\{([^{}]*)\}", r"\1", text)
        if new == text:
            return " ".join(text.split())
        text = new


def _tex_rows(tex: str, label: str) -> list[list[str]]:
    """Body rows (cells as text) of the tabular of the table labelled ``label``."""
    end = tex.index(f"\\label{{{label}}}")
    start = tex.rindex("\\begin{tabular}", 0, end)
    body = tex[start:tex.index("\\end{tabular}", start)]
    body = re.sub(r"\\(toprule|midrule|bottomrule)", "", body.split("\n", 1)[1])
    rows = []
    for chunk in body.split("\\\\"):
        if "\\multicolumn" in chunk or not re.search(r"\d", chunk):
            continue
        rows.append([_strip_tex(c) for c in chunk.split("&")])
    return rows


@pytest.mark.parametrize("key", list(TABLES))
def test_published_numbers_are_the_papers(key, paper_tex):
    table = TABLES[key]
    if not table.number:
        pytest.skip(f"{key} is not a table of the paper")
    tex_rows = _tex_rows(paper_tex, table.label)
    # Rows without a single published value (Table 3's retrieval rows) are not in the paper.
    # Table 3's added Clean columns are Table 1's numbers, not in its own tabular.
    added = table.added_columns
    ours = [(r.label, list(r.paper[added:])) for s in table.sections for r in s.rows
            if any(r.paper)]
    width = len(table.columns) - added + 1
    assert [(r[-width], r[-width + 1:]) for r in tex_rows] == ours
