"""The table sweeps: every config agrees with the tables and composes with the training app; cells
run through the real Hydra multirun machinery on a tiny prepared scene; only missing cells rerun."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from filelock import FileLock
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from PIL import Image

from robustloc.data.layout import image_path, write_sequence_meta
from robustloc.data.poses import write_prepared_poses
from robustloc.data.splits import PAPER_SPLITS
from robustloc.paper import plan, published, render, reproduce, speed, tables
from robustloc.paper.published import SCALES, SCENES, SWEEP_SCENES, TABLES
from robustloc.paper.sweeps import SweepResults
from robustloc.training.configs import CONFIG_DIR
from tests.helpers import errors, write_run

EXPERIMENTS = reproduce.EXPERIMENTS
SWEEPS = plan.sweep_names()


def sweep_file(scale: str, sweep: str) -> Path:
    return EXPERIMENTS / "sweep" / scale / f"{sweep}.yaml"


def sweep_params(scale: str, sweep: str) -> dict[str, list[str]]:
    cfg = yaml.safe_load(sweep_file(scale, sweep).read_text())
    params = (((cfg.get("hydra") or {}).get("sweeper") or {}).get("params")) or {}
    return {k: str(v).split(",") for k, v in params.items()}


def compose_sweep(scale: str, sweep: str, extra: list[str] | None = None):
    """The config of the first job of the sweep, as the training app composes it."""
    first = [f"{k}={v[0]}" for k, v in sweep_params(scale, sweep).items()]
    overrides = [f"hydra.searchpath=[file://{EXPERIMENTS}]", f"+sweep={scale}/{sweep}", *first]
    app = "retrieval" if sweep == "retrieval" else "config"  # robustloc.training.retrieval's
    with initialize_config_dir(CONFIG_DIR, version_base="1.3"):
        return compose(app, overrides=overrides + (extra or []), return_hydra_config=True)


# ---------------------------------------------------------------------------------------------
# The configs agree with the tables


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("sweep", SWEEPS)
def test_sweep_params_are_exactly_the_cells_the_tables_read(scale, sweep):
    """A sweep config's own product of values is exactly the runs of that sweep that set only
    its keys (RobustLoc's, every seed included); the others (a baseline with its window size,
    a control with one more override) are launched per group."""
    if not plan.sweep_cells(sweep, scale):
        pytest.skip(f"no {sweep} sweep at the {scale} scale")
    params = sweep_params(scale, sweep)
    assert set(params) <= set(plan.sweep_keys(sweep, scale))
    jobs = [dict(zip(params, combo, strict=True)) for combo in itertools.product(*params.values())]
    runs = plan.sweep_runs(sweep, scale)
    own = [r for r in runs if set(r) == set(params)]
    if not own:
        assert not params
    else:
        assert sorted(map(sorted, map(dict.items, jobs))) == sorted(map(sorted, map(dict.items,
                                                                                     own)))
    launched = [dict(zip(g, combo, strict=True)) for g in reproduce.launch_groups(runs)
                for combo in itertools.product(*g.values())]
    assert sorted(map(sorted, map(dict.items, launched))) == sorted(map(sorted, map(dict.items,
                                                                                     runs)))


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("label", sorted(published.BASELINES))
def test_every_baseline_composes_at_every_scale_with_the_scales_trunk(scale, label):
    select = published.BASELINES[label]
    cfg = compose_sweep(scale, "baselines", [f"{k}={v}" for k, v in select.items()])
    assert cfg.hydra.runtime.choices["model"] == select["model"]
    assert cfg.data.n_frames == int(select["data.n_frames"])
    assert "heads" not in cfg.model  # RobustLoc's widths stay out of the baselines' nodes
    assert cfg.model.backbone == ("resnet34" if scale == "paper" else "resnet18")


@pytest.mark.parametrize("scale", SCALES)
def test_retrieval_reads_the_robustloc_run_of_its_own_cell(scale):
    cfg = compose_sweep(scale, "retrieval")
    seed = ",seed=${seed}" if published.SEEDS[scale] else ""
    # Resolved in the job, where Hydra names the data choice and the folder is the perturbed
    # sweep's run of the same data (and seed).
    path = OmegaConf.to_container(cfg, resolve=False)["ckpt_path"]
    assert path.endswith(f"/{scale}/perturbed/data=${{hydra:runtime.choices.data}}{seed}")
    assert {"data": cfg.hydra.runtime.choices.data} in plan.sweep_cells("perturbed", scale)
    assert reproduce.sweep_command(scale, "retrieval", {}, "basic", [])[2] == (
        "robustloc.training.retrieval")


def test_cpu_scale_is_procedural_64px_pretrained_resnet18_fixed_steps_and_seeds():
    cfg = compose_sweep("cpu", "perturbed")
    assert (cfg.data.image_size, cfg.model.backbone, cfg.model.weights) == (64, "resnet18",
                                                                          "synthetic")
    assert (cfg.module.frozen_stages, cfg.module.channels_last) == (1, True)
    scratch = compose_sweep("cpu", "perturbed", ["trunk=scratch"])
    assert (scratch.model.weights, scratch.module.frozen_stages) == ("none", -1)
    assert cfg.trainer.max_steps > 0 and cfg.trainer.get("max_time") is None
    assert cfg.data_root.endswith("data/cpu") and cfg.data.n_frames == published.TABLE_FRAMES["cpu"]
    assert set(cfg.extra_tests) == {"synth_loop_perturbed_medium", "synth_loop_perturbed_hard"}
    assert cfg.augmentation.name == published.FULL_AUGMENTATION["cpu"] == "less"
    assert list(cfg.loss.init) == [0.0, 0.0, 0.0, 0.0]  # equal initial weights at this scale
    for model in ("mapnet", "atloc_plus", "geoposenet"):
        assert list(compose_sweep("cpu", "perturbed", [f"model={model}"]).loss.init) == [0.0] * 4
        assert list(compose_sweep("smoke", "perturbed", [f"model={model}"]).loss.init) == [
            0.0, -3.0, 0.0, -3.0]  # the paper's elsewhere
    five, three = ["0", "1", "2", "3", "4"], ["0", "1", "2"]
    assert sweep_params("cpu", "perturbed")["seed"] == list(published.SEEDS["cpu"]) == five
    for sweep in ("ablation", "retrieval", "graph", "rotation", "robotcar", "4seasons"):
        assert sweep_params("cpu", sweep)["seed"] == list(plan.seeds_of(sweep, "cpu")) == five
    for sweep in ("perturbed_noisy", "frames"):
        assert sweep_params("cpu", sweep)["seed"] == list(plan.seeds_of(sweep, "cpu")) \
            == three
    assert cfg.hydra.sweep.dir.endswith("/cpu/perturbed")


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("sweep", SWEEPS)
def test_every_sweep_composes_with_the_training_app_on_the_tables_scene(scale, sweep):
    if not plan.sweep_cells(sweep, scale):
        pytest.skip(f"no {sweep} sweep at the {scale} scale")
    cfg = compose_sweep(scale, sweep)
    choices = cfg.hydra.runtime.choices
    assert choices["sweep"] == f"{scale}/{sweep}" and choices["scale"] == scale
    scene = SWEEP_SCENES.get(sweep)
    if scene is not None:
        assert choices["data"] == SCENES[scene][scale]
    assert cfg.data._target_ == "robustloc.data.datamodule.PoseDataModule"
    assert cfg.hydra.sweep.dir.endswith(f"/{scale}/{sweep}")
    # One folder per cell, named by the swept values alone (not by +sweep=...).
    first = sorted(f"{k}={v[0]}" for k, v in sweep_params(scale, sweep).items())
    assert cfg.hydra.sweep.subdir == ",".join(first)


def test_paper_scale_is_the_papers_implementation_settings():
    cfg = compose_sweep("paper", "robotcar")
    assert (cfg.model.backbone, cfg.model.weights, cfg.model.heads) == ("resnet34", "imagenet", 8)
    assert (cfg.model.t0, cfg.model.t1, cfg.model.t2) == (0.0, 1.0, 2.0)
    assert (cfg.data.image_size, cfg.data.batch_size, cfg.data.n_frames) == (128, 64, 9)
    # Every training frame trains and the last checkpoint is tested, as the authors trained.
    assert (cfg.data.val_split, cfg.monitor) == ("none", None)
    assert cfg.optimizer._target_ == "torch.optim.Adam"
    assert (cfg.optimizer.lr, cfg.optimizer.weight_decay) == (2e-4, 5e-4)
    assert (cfg.trainer.max_epochs, cfg.trainer.accelerator) == (300, "gpu")
    assert cfg.hydra.runtime.choices["data"] == "robotcar_loop_cross_day"
    frames = {int(n) for n in sweep_params("paper", "frames")["data.n_frames"]}
    paper_frames = published.TABLE_FRAMES["paper"]
    assert frames | {paper_frames} == set(published.FRAME_COUNTS) == {3, 5, 7, 9, 11}


def test_smoke_scale_is_small_and_every_launcher_composes():
    cfg = compose_sweep("smoke", "robotcar")
    assert cfg.trainer.accelerator == "cpu" and cfg.model.backbone == "resnet18"
    assert cfg.trainer.max_epochs == 1 and cfg.trainer.limit_train_batches <= 20
    assert cfg.data.n_frames == published.TABLE_FRAMES["smoke"] == 3
    frames = {int(n) for n in sweep_params("smoke", "frames")["data.n_frames"]}
    assert frames | {3} == set(published.FRAME_COUNTS)
    for launcher in ("basic", "joblib", "submitit_slurm", "slurm_gpu"):
        cfg = compose_sweep("smoke", "graph", [f"hydra/launcher={launcher}"])
        assert cfg.hydra.runtime.choices["hydra/launcher"] == launcher


def test_scenes_are_the_papers_splits_and_the_smoke_stand_ins_all_differ():
    assert {SCENES[s]["paper"] for s in SCENES} <= set(PAPER_SPLITS)
    stand_ins = [SCENES[s]["smoke"] for s in SCENES]
    assert len(set(stand_ins)) == len(stand_ins)
    for name in stand_ins:
        reproduce.data_config(name)


# ---------------------------------------------------------------------------------------------
# Only missing cells are launched


def test_pending_cells_skip_finished_runs_and_retry_failed_ones(tmp_path):
    sweeps = tmp_path / "smoke"
    write_run(sweeps, "graph", {"graph": "grid"}, test=errors(1.0, 1.0))
    write_run(sweeps, "graph", {"graph": "self_cross"}, status="failed", error="boom")
    write_run(sweeps, "rotation", {"rotation": "quat"}, test=errors(1.0, 1.0))
    write_run(sweeps, "rotation", {"rotation": "lie"}, finished=False)
    results = SweepResults(sweeps, "smoke")
    assert reproduce.pending_cells("graph", "smoke", results) == [{"graph": "self_cross"}]
    assert reproduce.pending_cells("rotation", "smoke", results) == [
        {"rotation": "lie"}, {"rotation": "matrix"}]
    assert reproduce.pending_cells("frames", "smoke", results) == [
        {"data.n_frames": n} for n in ("5", "7", "9", "11")]


def test_pending_cells_at_the_cpu_scale_are_one_run_per_cell_and_seed(tmp_path):
    sweeps = tmp_path / "cpu"
    write_run(sweeps, "graph", {"graph": "grid", "seed": "0"}, scale="cpu", test=errors(1.0, 1.0))
    write_run(sweeps, "graph", {"graph": "grid", "seed": "1"}, scale="cpu", status="failed")
    results = SweepResults(sweeps, "cpu")
    assert reproduce.pending_cells("graph", "cpu", results) == [
        {"graph": "grid", "seed": s} for s in "1234"] + [
        {"graph": "self_cross", "seed": s} for s in "01234"]


def test_launch_groups_cover_exactly_the_pending_cells():
    assert reproduce.launch_groups([]) == []
    assert reproduce.launch_groups([{"g": "a"}, {"g": "b"}]) == [{"g": ["a", "b"]}]
    product = [{"a": x, "b": y} for x in "12" for y in "xy"]
    assert reproduce.launch_groups(product) == [{"a": ["1", "2"], "b": ["x", "y"]}]
    ragged = product[:3]  # 1x 1y 2x: split on a, then each part is a product
    assert reproduce.launch_groups(ragged) == [{"a": ["1"], "b": ["x", "y"]},
                                               {"a": ["2"], "b": ["x"]}]
    # A network with its window size, three seeds each, and RobustLoc's runs without a model key.
    mixed = [{"model": m, "n": n, "seed": s} for m, n in (("p", "1"), ("a", "1"), ("m", "3"))
             for s in "01"] + [{"seed": s} for s in "01"]
    assert reproduce.launch_groups(mixed) == [
        {"model": ["p", "a"], "n": ["1"], "seed": ["0", "1"]},
        {"model": ["m"], "n": ["3"], "seed": ["0", "1"]},
        {"seed": ["0", "1"]},
    ]


def test_scale_defaults_to_paper_only_when_real_data_is_given():
    assert reproduce.choose_scale(None, {})[0] == "smoke"
    assert reproduce.choose_scale(None, {"DATA_ROOT": "/data"})[0] == "paper"
    assert reproduce.choose_scale(None, {"DATA_ROOT": "/data", "SCALE": "smoke"})[0] == "smoke"
    assert reproduce.choose_scale("paper", {"SCALE": "smoke"})[0] == "paper"
    with pytest.raises(ValueError, match="SCALE='huge': expected one of smoke, cpu, paper"):
        reproduce.choose_scale(None, {"SCALE": "huge"})


def test_paper_data_check_names_each_missing_scene_and_its_prepare_command(tmp_path):
    lines = reproduce.check_paper_data(tmp_path)
    assert len(lines) == 7  # robotcar_loop, _full, three 4Seasons scenes, two perturbed
    assert lines[0].startswith(f"{tmp_path / 'robotcar_loop'}: 2014-06-26-08-53-56, ")
    assert any("robustloc-prepare perturb" in line and "--preset hard" in line for line in lines)


# ---------------------------------------------------------------------------------------------
# Cells through the real sweep machinery (training app, Hydra multirun) on a tiny scene

#: Overrides that make a job take seconds: tiny images and windows, one batch of each stage.
TINY = ["data.image_size=16", "data.batch_size=2", "data.eval_batch_size=4",
        "trainer.limit_train_batches=1", "trainer.limit_val_batches=1",
        "trainer.limit_test_batches=1"]


def write_scene(root: Path, data: str, n: int = 24, size: int = 16) -> None:
    """A prepared scene for data config ``data``: images of a colour ramp along an arc."""
    cfg = reproduce.data_config(data)
    names = list(cfg["train_sequences"]) + list(cfg["test_sequences"])
    for k, seq in enumerate(names):
        seq_dir = root / str(cfg["scene"]) / str(seq)
        if (seq_dir / "meta.json").exists():
            continue
        (seq_dir / "images").mkdir(parents=True)
        timestamps = np.arange(n, dtype=np.int64) * 100_000 + 1
        angle = np.linspace(0.0, 1.0, n) + 0.02 * k
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:, 0, 0] = poses[:, 1, 1] = np.cos(angle)
        poses[:, 1, 0] = np.sin(angle)
        poses[:, 0, 1] = -np.sin(angle)
        poses[:, :2, 3] = 40.0 * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        for i, ts in enumerate(timestamps):
            img = np.zeros((size, size + 4, 3), np.uint8)
            img[..., 0] = 10 * i
            img[..., 1] = 12 * np.arange(size + 4)[None, :]
            Image.fromarray(img).save(image_path(seq_dir, int(ts)))
        write_prepared_poses(seq_dir / "poses.txt", timestamps, poses)
        write_sequence_meta(seq_dir, {"source": "test", "image_size": [size, size + 4],
                                      "camera": None})


def run_sweep(tmp_path: Path, sweep: str, cell: dict[str, str], size: int = 16
              ) -> subprocess.CompletedProcess:
    """One cell of ``sweep`` at smoke scale on a tiny scene of ``size`` px images."""
    data = cell.get("data") or SCENES[SWEEP_SCENES[sweep]]["smoke"]
    write_scene(tmp_path / "data", data, size=size)
    tiny = [f"data.image_size={size}" if o.startswith("data.image_size=") else o for o in TINY]
    cmd = reproduce.sweep_command("smoke", sweep, {k: [v] for k, v in cell.items()}, "basic",
                                  tiny)
    env = {**os.environ, "SWEEPS_DIR": str(tmp_path / "sweeps"),
           "SMOKE_DATA_ROOT": str(tmp_path / "data")}
    return subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)


@pytest.mark.slow
def test_a_frames_cell_runs_as_a_hydra_multirun_and_fills_its_table_cell(tmp_path):
    proc = run_sweep(tmp_path, "frames", {"data.n_frames": "5"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    sweeps = tmp_path / "sweeps" / "smoke"
    run_dirs = [p.parent for p in (sweeps / "frames").rglob("results.json")]
    assert [d.relative_to(sweeps).as_posix() for d in run_dirs] == [
        "frames/" + ",".join(sorted(["data.n_frames=5", *TINY]))]
    results = SweepResults(sweeps, "smoke")
    value = results.value(TABLES["frames"].sections[0].rows[1].ours[1])
    assert isinstance(value, str) and float(value) >= 0.0
    # The cell is that run's test mean translation error, as the tables round it (2 decimals).
    run_results = json.loads((run_dirs[0] / "results.json").read_text())
    assert run_results["status"] == "ok"
    assert value == f"{run_results['test']['t_mean']:.2f}"
    assert reproduce.pending_cells("frames", "smoke", results) == [
        {"data.n_frames": n} for n in ("7", "9", "11")]
    out = tmp_path / "tables"
    assert tables.main(["--sweeps", str(sweeps), "--out", str(out), "--scale", "smoke"]) == 0
    row = next(line for line in (out / "frames.md").read_text().splitlines()
               if line.startswith("| Mean Error (m), this code [smoke] |"))
    assert row.split(" | ")[2] == value and "n/a [" in row


ONE_CELL_OF_EACH_TABLE = {
    "robotcar": ("robotcar", {"data": "synth_robotcar"}),
    "4seasons": ("4seasons", {"data": "synth_loop_a"}),
    "perturbed": ("perturbed", {"data": "synth_robotcar_medium"}),
    "ablation": ("ablation", {"ablation": "base"}),
    "graph_rotation": ("graph", {"graph": "grid"}),
    "frames": ("frames", {"data.n_frames": "7"}),
}


@pytest.mark.slow
@pytest.mark.parametrize("table", list(ONE_CELL_OF_EACH_TABLE))
def test_one_cell_of_each_table_runs_through_the_sweep_machinery(tmp_path, table):
    sweep, cell = ONE_CELL_OF_EACH_TABLE[table]
    # The grid graph needs a diffused feature map of 2 x 2 or more: 48 px images.
    proc = run_sweep(tmp_path, sweep, cell, size=48 if sweep == "graph" else 16)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = SweepResults(tmp_path / "sweeps" / "smoke", "smoke")
    filled = render.fill(TABLES[table], results)
    assert filled.filled >= 1, filled.notes
    assert reproduce.pending_cells(sweep, "smoke", results) == [
        c for c in plan.sweep_cells(sweep, "smoke") if c != cell]


def test_reproduce_dry_run_launches_only_missing_cells(tmp_path, capsys):
    sweeps = tmp_path / "sweeps"
    write_run(sweeps / "smoke", "graph", {"graph": "grid"}, test=errors(1.0, 1.0))
    assert reproduce.main(["--scale", "smoke", "--sweeps-root", str(sweeps), "--only", "graph",
                           "--only", "rotation", "--dry-run", "--no-data"]) == 0
    out = capsys.readouterr().out
    assert "[sweep] smoke/graph: 1 of 2 runs to run" in out
    assert "+sweep=smoke/graph graph=self_cross\n" in out
    assert "+sweep=smoke/rotation rotation=quat,lie,matrix\n" in out
    assert "$ python -m robustloc.training.train -m --config-dir" in out
    assert sys.executable not in out


def test_reproduce_dry_run_at_the_cpu_scale_launches_every_seed_and_the_retrieval_app(tmp_path,
                                                                                     capsys):
    sweeps = tmp_path / "sweeps"
    write_run(sweeps / "cpu", "perturbed", {"data": "synth_loop", "seed": "1"}, scale="cpu",
              test=errors(1.0, 1.0))
    # --sweeps-dir, the old spelling of --sweeps-root: the same folder, with a notice.
    assert reproduce.main(["--scale", "cpu", "--sweeps-dir", str(sweeps), "--only", "perturbed",
                           "--only", "retrieval", "--dry-run", "--no-data"]) == 0
    out, err = capsys.readouterr()
    assert ("python -m robustloc.paper.reproduce: --sweeps-dir is deprecated, use --sweeps-root "
            "(same meaning)") in err.splitlines()
    assert f"runs {sweeps / 'cpu'};" in out
    # RobustLoc's seeds 0, 2, 3, 4 (1 is done), the baselines a sweep per window size.
    assert "+sweep=cpu/perturbed data=synth_loop seed=0,2,3,4\n" in out
    assert ("+sweep=cpu/perturbed data=synth_loop data.n_frames=1 "
            "model=geoposenet,atloc,coordinet,irpnet seed=0,1,2,3,4\n") in out
    assert "$ python -m robustloc.training.retrieval -m --config-dir" in out
    assert ("+sweep=cpu/retrieval data=synth_loop retrieval.oracle=false,true "
            "seed=0,1,2,3,4\n") in out
    # The control: the base model in the same sweep, tested on the same clean and perturbed sets
    # (also Table 4's base row).
    assert "+sweep=cpu/perturbed ablation=base data=synth_loop seed=0,1,2,3,4\n" in out
    # One line per sweep that says how many of its runs (cells x seeds) remain.
    assert "[sweep] cpu/perturbed: 44 of 45 runs to run" in out


def test_reproduce_dry_run_launches_the_diagnosis_design(tmp_path, capsys):
    sweeps = tmp_path / "sweeps"
    assert reproduce.main(["--scale", "cpu", "--sweeps-root", str(sweeps), "--only", "diagnosis",
                           "--dry-run", "--no-data"]) == 0
    out = capsys.readouterr().out
    seeds = ",".join(str(s) for s in range(8))
    assert "[sweep] cpu/diagnosis: 48 of 48 runs to run" in out  # 6 cells x 8 seeds
    assert (f"+sweep=cpu/diagnosis ablation=base,full seed={seeds} trainer.max_steps=400,1600\n"
            in out)
    assert (f"+sweep=cpu/diagnosis ablation=full model.scaled_attention=true seed={seeds} "
            "trainer.max_steps=400,1600\n") in out
    cfg = compose_sweep("cpu", "diagnosis", ["model.scaled_attention=true"])
    assert cfg.model.scaled_attention is True and cfg.scheduler.T_max == 400
    assert cfg.callbacks.attention_stats._target_.endswith("AttentionStats")


class _FakeCase:
    """Stands in for robustloc.paper.speed.Case with fixed latencies (ms) per frame count."""

    LATENCY = {3: [10.0, 30.0, 20.0], 5: [40.0, 40.0, 50.0], 7: [80.0] * 3, 9: [100.0] * 3,
               11: [125.0, 999.0, 125.0]}

    def __init__(self, model_name, backbone, n, size, device):
        assert (model_name, backbone, size) == ("robustloc", "resnet34", 128)
        self.times = iter(self.LATENCY[n])

    def forward(self):
        return None

    def timed(self, fn):
        fn()
        return next(self.times)


def test_speed_row_is_1000_over_the_median_forward_ms_of_the_benchmark(tmp_path, monkeypatch):
    monkeypatch.setattr(speed, "Case", _FakeCase)
    out = tmp_path / "frames" / "benchmark.json"
    record = reproduce.run_benchmark(out, "cpu", 3)
    assert record["status"] == "ok" and record["device"].startswith("cpu (")
    assert record["iters_per_s"] == {"3": 50.0, "5": 25.0, "7": 12.5, "9": 10.0, "11": 8.0}
    cells = TABLES["frames"].sections[0].rows[0].ours
    results = SweepResults(tmp_path, "smoke")
    assert [results.value(c) for c in cells] == ["50", "25", "12.5", "10", "8"]


def test_a_broken_benchmark_is_a_failed_record_that_the_table_notes(tmp_path, monkeypatch):
    def broken(*args):
        raise RuntimeError("no such device")

    monkeypatch.setattr(speed, "Case", broken)
    record = reproduce.run_benchmark(tmp_path / "frames" / "benchmark.json", "cpu", 1)
    assert record["status"] == "failed" and "RuntimeError: no such device" in record["error"]
    value = SweepResults(tmp_path, "smoke").value(TABLES["frames"].sections[0].rows[0].ours[0])
    assert value.reason.startswith("benchmark failed: RuntimeError: no such device")


def test_reproduce_refuses_in_one_line_while_another_writer_holds_a_scene(tmp_path, monkeypatch,
                                                                         capsys):
    root = tmp_path / "data"
    monkeypatch.setenv("SMOKE_DATA_ROOT", str(root))
    scene_dir = root / reproduce.SMOKE_SCENES[0]
    scene_dir.mkdir(parents=True)
    with FileLock(scene_dir / ".prepare.lock", timeout=0):
        status = reproduce.main(["--scale", "smoke", "--sweeps-root", str(tmp_path / "sweeps"),
                                 "--only", "graph"])
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert status == 2 and len(lines) == 1, captured.err
    assert lines[0].startswith("robustloc.paper.reproduce: error: ")
    assert str(scene_dir) in lines[0] and "another robustloc-prepare" in lines[0]
    assert "[sweep]" not in captured.out
