"""The 7-Scenes / Cambridge tables: sweep configs agree with the benchmarks and compose; the
table holds our medians and their average, the published rows and their citations, our recall."""

from __future__ import annotations

import json
import os
import subprocess

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from robustloc.metrics import INDOOR_THRESHOLDS, recall_key
from robustloc.paper import reproduce
from robustloc.paper.landmarks import BENCHMARKS, PUBLISHED, Published, benchmark_markdown
from robustloc.training.configs import CONFIG_DIR
from tests.helpers import write_run
from tests.paper.test_sweeps import TINY, write_scene

EXPERIMENTS = reproduce.EXPERIMENTS


def _params(scale: str, key: str) -> list[str]:
    cfg = yaml.safe_load((EXPERIMENTS / "sweep" / scale / f"{key}.yaml").read_text())
    return str(cfg["hydra"]["sweeper"]["params"]["data"]).split(",")


@pytest.mark.parametrize("scale", ["smoke", "paper"])
@pytest.mark.parametrize("key", list(BENCHMARKS))
def test_sweep_runs_exactly_the_scenes_of_the_table_and_composes(scale, key):
    benchmark = BENCHMARKS[key]
    params = _params(scale, key)
    assert params == list(benchmark.configs[scale].values())
    overrides = [f"hydra.searchpath=[file://{EXPERIMENTS}]", f"+sweep={scale}/{key}",
                 f"data={params[0]}"]
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
    assert cfg.data.scene and cfg.hydra.sweep.dir.endswith(f"{scale}/{key}")
    thresholds = OmegaConf.to_container(cfg.module.thresholds, resolve=True)
    assert thresholds == [list(p) for p in benchmark.thresholds]


def _metrics(t: float, r: float, recalls: dict[str, float]) -> dict[str, float]:
    return {"t_mean": 2 * t, "t_median": t, "r_mean": 2 * r, "r_median": r, **recalls}


def test_table_of_our_runs_and_the_published_rows(tmp_path):
    sweeps = tmp_path / "paper"
    keys = [recall_key(*p) for p in INDOOR_THRESHOLDS]
    values = {"chess": (0.10, 3.0), "fire": (0.30, 9.0)}
    for scene, (t, r) in values.items():
        write_run(sweeps, "7scenes", {"data": f"7scenes_{scene}"}, scale="paper",
                  test=_metrics(t, r, {keys[0]: 0.25, keys[1]: 0.5}))
    # A failed run and a run of another sweep are not ours.
    write_run(sweeps, "7scenes", {"data": "7scenes_heads"}, scale="paper", status="failed",
              error="boom", test=_metrics(9, 9, {}))
    write_run(sweeps, "7scenes", {"data": "7scenes_office"}, scale="smoke",
              test=_metrics(9, 9, {}), subdir="other")
    text = benchmark_markdown("7scenes", sweeps, "paper")
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in text.splitlines() if line.startswith("| ")}
    ours = rows["RobustLoc (this code)"]
    assert ours[:3] == ["0.10 / 3.00", "0.30 / 9.00", "-"] and ours[-1] == "-"
    assert rows["Chess"] == ["0.250", "0.500", "-", "-"] and rows["Heads"] == ["-"] * 4
    assert "Not run yet" in text and "Heads, Office, Pumpkin, Kitchen, Stairs" in text
    atloc = next(v for k, v in rows.items() if k.startswith("AtLoc"))
    assert atloc[0] == "0.10 / 4.07" and atloc[-1] == "-"
    mst = next(v for k, v in rows.items() if k.startswith("MS-Transformer"))
    assert mst[:-1] == ["-"] * 7 and mst[-1] == "0.18 / 7.28"
    for entry in (p for p in PUBLISHED if p.benchmark == "7scenes"):
        assert entry.citation in text and entry.source in text


def test_average_over_scenes_when_every_scene_has_a_figure(tmp_path):
    sweeps = tmp_path / "smoke"
    for config, t in (("synth_loop_a", 1.0), ("synth_loop_b", 2.0)):
        write_run(sweeps, "cambridge", {"data": config}, scale="smoke",
                  test=_metrics(t, 10 * t, {}))
    entry = Published("X", "cambridge", "cite", "src",
                      {s: (1.0, 4.0) for s in BENCHMARKS["cambridge"].scenes})
    text = benchmark_markdown("cambridge", sweeps, "smoke", published=[entry])
    [ours] = [line for line in text.splitlines() if line.startswith("| RobustLoc")]
    assert ours.split("|")[-2].strip() == "1.50 / 15.00"
    [theirs] = [line for line in text.splitlines() if line.startswith("| X [1]")]
    assert theirs.split("|")[-2].strip() == "1.00 / 4.00"
    assert "Smoke scale" in text


def test_two_scenes_average_their_per_scene_values_not_the_pooled_frames(tmp_path):
    """Two scenes of the smoke 7-Scenes stand-in with known per-scene medians, recalls and
    areas: every average is the mean of the two scenes' values."""
    sweeps = tmp_path / "smoke"
    keys = [recall_key(*p) for p in INDOOR_THRESHOLDS] + ["auc_0.1m_10deg"]
    scenes = {"synth_loop_a": (0.10, 4.0, [0.2, 0.4, 0.5, 0.30]),
              "synth_loop_b": (0.50, 8.0, [0.6, 0.8, 0.9, 0.10])}
    for config, (t, r, recalls) in scenes.items():
        write_run(sweeps, "7scenes", {"data": config}, scale="smoke",
                  test=_metrics(t, r, dict(zip(keys, recalls, strict=True))))
    text = benchmark_markdown("7scenes", sweeps, "smoke")
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in text.splitlines() if line.startswith("| ")}
    assert rows["RobustLoc (this code)"] == ["0.10 / 4.00", "0.50 / 8.00", "0.30 / 6.00"]
    assert rows["Scene"] == keys
    assert rows["Chess"] == ["0.200", "0.400", "0.500", "0.300"]
    assert rows["Average"] == ["0.400", "0.600", "0.700", "0.200"]
    assert "the mean over the scenes of each scene's value" in text
    # With a scene missing there is no average.
    (sweeps / "7scenes" / "data=synth_loop_b" / "results.json").unlink()
    text = benchmark_markdown("7scenes", sweeps, "smoke")
    [average] = [line for line in text.splitlines() if line.startswith("| Average")]
    assert average == "| Average | - | - | - | - |"


def test_command_writes_both_tables(tmp_path, capsys):
    from robustloc.paper.landmarks import main

    (tmp_path / "sweeps").mkdir()
    assert main(["--sweeps", str(tmp_path / "sweeps"), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "7scenes.md").read_text().startswith("## 7-Scenes")
    assert (tmp_path / "out" / "cambridge.md").is_file()
    capsys.readouterr()
    with pytest.raises(SystemExit) as bad:
        main(["--sweeps", str(tmp_path / "none"), "--out", str(tmp_path / "out")])
    assert bad.value.code == 2 and "none" in capsys.readouterr().err


@pytest.mark.slow
def test_smoke_stand_in_runs_as_a_hydra_multirun_and_fills_the_table(tmp_path):
    """One stand-in scene of the 7-Scenes smoke sweep through the training app (no download):
    the run lands where the table reads it, with the indoor recall."""
    write_scene(tmp_path / "data", "synth_loop_a")
    cmd = reproduce.sweep_command("smoke", "7scenes", {"data": ["synth_loop_a"]}, "basic", TINY)
    env = {**os.environ, "SWEEPS_DIR": str(tmp_path / "sweeps"),
           "SMOKE_DATA_ROOT": str(tmp_path / "data")}
    proc = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    sweeps = tmp_path / "sweeps" / "smoke"
    [results_file] = (sweeps / "7scenes").rglob("results.json")
    test = json.loads(results_file.read_text())["test"]
    assert {recall_key(*p) for p in INDOOR_THRESHOLDS} <= set(test)
    text = benchmark_markdown("7scenes", sweeps, "smoke")
    [ours] = [line for line in text.splitlines() if line.startswith("| RobustLoc")]
    assert ours.split("|")[2].strip() == f"{test['t_median']:.2f} / {test['r_median']:.2f}"
    assert "Not run yet (no finished run of sweep smoke/7scenes): Fire." in text
