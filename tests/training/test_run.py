"""The Hydra apps: compose API and console runs, results.json, eval = fit's test, resume, sweeps."""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf

from robustloc.data.datamodule import PoseDataModule
from robustloc.data.layout import read_sequence
from robustloc.metrics import (
    AUC_BOUNDS,
    METRICS,
    OUTDOOR_THRESHOLDS,
    REPORTED_THRESHOLDS,
    auc_key,
    recall_key,
)
from robustloc.training.configs import CONFIG_DIR
from robustloc.training.mean_pose import mean_pose_errors
from robustloc.training.run import run
from robustloc.trajectory import read_tum
from tests.helpers import read_rrd_poses, run_hydra_app, train_tiny_run

REPO = Path(__file__).resolve().parents[2]

# A network and data small enough for a CPU step in well under a second (conf/debug/test.yaml).
TINY = ["debug=test"]
# A few real steps (fast_dev_run disables checkpoints and loggers).
SHORT = ["trainer.max_epochs=1", "trainer.limit_train_batches=2", "trainer.limit_val_batches=1",
         "trainer.limit_test_batches=2", "trainer.num_sanity_val_steps=0"]


def _cfg(root: Path, run_dir: Path, *overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("config", overrides=[f"data_root={root}", *TINY, *overrides,
                                            f"run_dir={run_dir}"])


def _results(run_dir: Path) -> dict:
    return json.loads((run_dir / "results.json").read_text())


def test_fast_dev_run_compose_api_writes_results(tiny_root, tmp_path):
    value = run(_cfg(tiny_root, tmp_path, "trainer.fast_dev_run=true"),
                overrides=["trainer.fast_dev_run=true"])
    res = _results(tmp_path)
    assert res["status"] == "ok" and res["error"] is None
    assert res["overrides"] == ["trainer.fast_dev_run=true"]
    outdoor = {recall_key(*pair) for pair in OUTDOOR_THRESHOLDS}
    assert set(res["val"]) == {*METRICS, *outdoor}
    assert set(res["test"]) == {*METRICS, *(recall_key(*p) for p in REPORTED_THRESHOLDS),
                                *(auc_key(*b) for b in AUC_BOUNDS)}
    assert value == res["val"]["t_median"] and math.isfinite(value)
    assert set(res["test_per_sequence"]) <= {"test_a", "test_b"}
    # fast_dev_run tests one batch (eval_batch_size=8 windows): the first 8 frames of test_a,
    # so that sequence's metrics are the overall ones.
    assert set(res["test_per_sequence"]) == {"test_a"}
    assert res["test_per_sequence"]["test_a"] == pytest.approx(res["test"], rel=1e-12)


def test_a_run_ends_with_its_table_beside_the_mean_pose_baseline(tiny_root, tmp_path, capsys):
    run(_cfg(tiny_root, tmp_path, *SHORT, "logger=csv", "figures=true"))
    res = _results(tmp_path)
    out = capsys.readouterr().out
    summary = out[out.index("Test errors"):].splitlines()
    [row] = [line for line in summary if line.startswith("all ")]
    values = [float(x) for x in row.replace("|", " ").split()[1:]]
    # limit_test_batches=2 of eval_batch_size=8 windows: the first 16 of test_a's 24 frames
    # (the test loader is in order), none of test_b's; the summary says so.
    assert res["test_frames"] == {"scored": {"test_a": 16, "test_b": 0, "all": 16},
                                  "of": {"test_a": 24, "test_b": 24, "all": 48}}
    assert ("Test errors on 16 of 48 test frames (test_a 16 of 24, test_b none of 24; "
            "trainer.limit_test_batches stops the test early)") in out
    assert [line.split("|")[0].strip() for line in summary[5:8]] == ["test_a", "test_b", "all"]
    # The model's overall errors to 4 significant figures, then the baseline's, which is the
    # training split's mean pose scored on the same test frames (robustloc.training.mean_pose).
    model = [res["test"][k] for k in ("t_mean", "t_median", "r_mean", "r_median")]
    assert values[:4] == [float(f"{v:.4g}") for v in model]
    baseline = mean_pose_errors(
        [read_sequence(tiny_root / "synth_loop" / n).poses for n in ("train_a", "train_b")],
        read_sequence(tiny_root / "synth_loop" / "test_a").poses[:16])
    assert res["baseline"]["all"] == pytest.approx(baseline, rel=1e-12)
    assert set(res["baseline"]) == {"test_a", "all"}
    assert values[4:] == [float(f"{baseline[k]:.4g}")
                          for k in ("t_mean", "t_median", "r_mean", "r_median")]
    assert f"run folder:      {tmp_path}" in out and f"{tmp_path / 'results.json'}" in out
    # The run's page, and its cumulative error curves: a line per test sequence.
    assert f"report page:     {tmp_path / 'report.html'}" in out
    curves = (tmp_path / "trajectories" / "cumulative_errors.csv").read_text().splitlines()
    assert {line.split(",")[1] for line in curves[1:]} == set(res["test_per_sequence"])
    assert (tmp_path / "trajectories" / "cumulative_errors.png").is_file()
    # The resolved config is kept in the run folder and logged as hyperparameters.
    saved = OmegaConf.load(tmp_path / "config.yaml")
    assert saved.model.backbone == "resnet18" and saved.data.n_frames == 3
    [hparams] = tmp_path.rglob("hparams.yaml")
    logged = OmegaConf.load(hparams)
    # Nested, as resolved: the logger keeps the config's structure.
    assert logged.model.backbone == "resnet18" and logged.data.n_frames == 3
    assert logged.optimizer.lr == saved.optimizer.lr


def test_eval_from_checkpoint_reproduces_fit_test_metrics(tiny_root, tmp_path):
    fit_dir, eval_dir = tmp_path / "fit", tmp_path / "eval"
    run(_cfg(tiny_root, fit_dir, *SHORT))
    fit = _results(fit_dir)
    assert fit["status"] == "ok"
    assert fit["best_ckpt"] and Path(fit["best_ckpt"]).is_file()
    assert (fit_dir / "checkpoints" / "last.ckpt").is_file()
    # With rerun-sdk (robustloc[viz]) the test trajectories also become a rerun recording.
    recording = importlib.util.find_spec("rerun") is not None
    rerun = [f"rerun={eval_dir / 'test.rrd'}"] if recording else []
    run(_cfg(tiny_root, eval_dir, *SHORT, f"ckpt_path={fit['best_ckpt']}", *rerun),
        mode="eval")
    ev = _results(eval_dir)
    assert ev["status"] == "ok" and ev["best_ckpt"] == fit["best_ckpt"]
    for split in ("val", "test"):
        assert ev[split] == pytest.approx(fit[split], rel=1e-9, abs=1e-9)
    for name in ("test_a.pred.tum", "test_a.gt.tum"):
        assert (eval_dir / "trajectories" / name).read_text() == (
            fit_dir / "trajectories" / name).read_text()
    if recording:
        assert ev["rerun"] == str(eval_dir / "test.rrd")
        _, t, _ = read_tum(eval_dir / "trajectories" / "test_a.pred.tum")
        _, t_read, _ = read_rrd_poses(eval_dir / "test.rrd", "/world/test_a/estimate")
        np.testing.assert_allclose(t_read, t, rtol=0, atol=1e-3)


def test_resume_from_last_ckpt_continues_at_the_saved_step(tiny_root, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    common = ["trainer.limit_val_batches=1", "trainer.num_sanity_val_steps=0", "test=false",
              "trainer.max_epochs=10"]
    run(_cfg(tiny_root, first, *common, "trainer.max_steps=2"))
    last = first / "checkpoints" / "last.ckpt"
    saved = torch.load(last, map_location="cpu", weights_only=True)
    assert saved["global_step"] == 2
    run(_cfg(tiny_root, second, *common, "trainer.max_steps=3", f"ckpt_path={last}"))
    resumed = torch.load(second / "checkpoints" / "last.ckpt", map_location="cpu",
                         weights_only=True)
    assert resumed["global_step"] == 3
    # Adam's own step counter carries on: the optimiser state was restored too.
    assert float(resumed["optimizer_states"][0]["state"][0]["step"]) == 3.0
    steps = pd.read_csv(second / "csv" / "metrics.csv").dropna(subset=["train/loss"])["step"]
    assert steps.tolist() == [2]


def test_ctrl_c_prints_a_resume_command_that_works_as_printed(tiny_root, tmp_path, caplog):
    import shlex
    import signal

    first = tmp_path / "first"
    own = ["trainer.max_steps=3", "model.decoder_hidden=48", "test=false",
           "trainer.limit_val_batches=1", "trainer.num_sanity_val_steps=0"]
    stop = ["+callbacks.stop._target_=tests.training.test_module._Sabotage",
            "+callbacks.stop.at=1", "+callbacks.stop.what=ctrl-c"]
    try:
        with pytest.raises(SystemExit):  # Lightning turns Ctrl-C into a graceful exit(1)
            run(_cfg(tiny_root, first, *own, *stop), overrides=[*own, *stop])
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)  # Lightning ignores SIGINT after
    last = first / "checkpoints" / "last.ckpt"
    res = _results(first)
    assert res["status"] == "failed" and "interrupted" in res["error"]
    assert res["last_ckpt"] == str(last) and last.is_file()
    [line] = [r.getMessage() for r in caplog.records if "resume with:" in r.getMessage()]
    printed = shlex.split(line.splitlines()[-1])
    # The run's own overrides, the checkpoint and the run's own folder.
    assert printed == ["robustloc-train", *own, *stop, f"ckpt_path={last}",
                       f"hydra.run.dir={first}"]
    # Run as printed (hydra.run.dir is the run_dir of the config), minus the Ctrl-C callback.
    again = [o for o in printed[1:] if o not in stop and not o.startswith("hydra.run.dir=")]
    run(_cfg(tiny_root, first, *again), overrides=again)
    resumed = torch.load(last, map_location="cpu", weights_only=True)
    assert resumed["global_step"] == 3 and _results(first)["status"] == "ok"
    assert _results(first)["last_ckpt"] == str(last)


def test_failed_job_is_recorded_and_reraised_outside_multirun(tiny_root, tmp_path):
    with pytest.raises(ValueError, match="backbone"):
        run(_cfg(tiny_root, tmp_path / "a", "model.backbone=resnet_nope"))
    res = _results(tmp_path / "a")
    assert res["status"] == "failed" and "backbone" in res["error"] and res["test"] is None
    # In a sweep the job reports failure, the sweep goes on.
    value = run(_cfg(tiny_root, tmp_path / "b", "model.backbone=resnet_nope"),
                raise_errors=False)
    assert value == math.inf and _results(tmp_path / "b")["status"] == "failed"


def test_eval_without_checkpoint_is_a_clear_error(tiny_root, tmp_path):
    with pytest.raises(ValueError, match="ckpt_path"):
        run(_cfg(tiny_root, tmp_path), mode="eval")


def test_rotation_group_sets_the_network_the_one_owner_of_the_rotation(tiny_root, tmp_path):
    cfg = _cfg(tiny_root, tmp_path, "rotation=matrix")
    assert cfg.model.rotation == "matrix" and "rotation" not in cfg.data
    model = instantiate(cfg.model)
    assert model.rotation.name == "matrix"
    assert model(torch.zeros(1, 3, 3, 32, 32))[model.output_level].shape[-1] == 3 + 9


def test_root_data_defaults_match_the_datamodule_signature(tiny_root, tmp_path):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        composed = compose("config", overrides=[f"data_root={tiny_root}", f"run_dir={tmp_path}"])
    cfg = OmegaConf.to_container(composed, resolve=True)
    signature = inspect.signature(PoseDataModule.__init__).parameters
    for key, value in cfg["data"].items():
        if key in ("_target_", "root", "scene", "train_sequences", "test_sequences"):
            continue
        assert key in signature, f"conf/config.yaml data.{key} is no PoseDataModule argument"
        if key not in ("augmentation", "seed"):
            assert value == signature[key].default, f"data.{key}"


def test_launcher_configs_compose(tiny_root, tmp_path):
    targets = {
        "basic": "hydra._internal.core_plugins.basic_launcher.BasicLauncher",
        "joblib": "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher",
        "submitit_slurm": "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher",
        "slurm_gpu": "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher",
    }
    for launcher in ("basic", "joblib", "submitit_slurm", "slurm_gpu"):
        with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
            cfg = compose("config", overrides=[f"hydra/launcher={launcher}"],
                          return_hydra_config=True)
        assert "_target_" in cfg.hydra.launcher
        assert cfg.hydra.launcher._target_ == targets[launcher], launcher
    assert cfg.hydra.launcher.gpus_per_node == 1


@pytest.mark.slow  # three real loggers, wandb's service process among them
def test_loggers_receive_the_trajectory_plot(tiny_root, tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_SILENT", "true")
    run(_cfg(tiny_root, tmp_path, *SHORT, "logger=[csv,tensorboard,wandb]", "figures=true"))
    assert _results(tmp_path)["status"] == "ok"
    assert (tmp_path / "trajectories" / "trajectories.png").is_file()
    assert (tmp_path / "csv" / "metrics.csv").is_file()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "tensorboard"), size_guidance={"images": 0})
    events.Reload()
    assert "test/trajectories" in events.Tags()["images"]
    offline = list((tmp_path / "wandb").glob("offline-run-*"))
    assert offline, "wandb did not run offline"
    assert list(offline[0].glob("files/media/images/test/trajectories*.png"))


@pytest.mark.slow
def test_console_multirun_over_graphs(tiny_root, tmp_path):
    sweep = tmp_path / "sweep"
    script = Path(sys.executable).with_name("robustloc-train")  # the console script
    launcher = ([str(script)] if script.is_file()
                else [sys.executable, "-m", "robustloc.training.train"])
    cmd = [*launcher, "-m", "graph=complete,grid,self_cross",
           f"data_root={tiny_root}", *TINY, "data.image_size=48", "trainer.fast_dev_run=true",
           f"hydra.sweep.dir={sweep}", "hydra.sweep.subdir=${hydra.job.num}"]
    env = {**os.environ, "HYDRA_FULL_ERROR": "1"}
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    # The sweep ends with one row per job (robustloc.training.summary.SweepSummary).
    summary = done.stdout[done.stdout.index("Sweep summary"):].splitlines()
    assert sum(line.startswith("graph=") and " ok " in line for line in summary) == 3
    for job, graph in enumerate(["complete", "grid", "self_cross"]):
        res = _results(sweep / str(job))
        assert res["status"] == "ok", res["error"]
        assert f"graph={graph}" in res["overrides"]
        saved = OmegaConf.load(sweep / str(job) / ".hydra" / "config.yaml")
        assert saved.model.graph == graph  # the group reaches the model's constructor argument
    # Evaluation rebuilds the network of the training run; the command line still overrides it.
    last = sweep / "1" / "checkpoints" / "last.ckpt"
    limits = ["trainer.limit_val_batches=1", "trainer.limit_test_batches=1", f"ckpt_path={last}"]
    overrides = ["model.decoder_hidden=64", *limits]  # trained with TINY's 32
    cfg = _cfg(tiny_root, tmp_path / "e1", *limits)
    run(cfg, overrides=limits, mode="eval")
    evaluated = OmegaConf.load(tmp_path / "e1" / "config.yaml")
    assert (evaluated.model.graph, evaluated.model.heads) == ("grid", 2)
    assert _results(tmp_path / "e1")["training_config"] == str(last)  # what the file records
    run(_cfg(tiny_root, tmp_path / "e2", *limits, "graph=complete"),
        overrides=["graph=complete", *limits], mode="eval")
    assert OmegaConf.load(tmp_path / "e2" / "config.yaml").model.graph == "complete"
    with pytest.raises(ValueError, match="do not fit the network of this config"):
        run(_cfg(tiny_root, tmp_path / "e3", *overrides), overrides=overrides, mode="eval")


def test_same_seed_same_run_other_seed_other_run(tiny_root, tmp_path):
    def val(seed: int, name: str) -> dict:
        run(_cfg(tiny_root, tmp_path / name, "trainer.fast_dev_run=true",
                 "trainer.deterministic=true", f"seed={seed}"))
        return _results(tmp_path / name)["val"]

    first = val(0, "a")
    assert val(0, "b") == first
    assert val(1, "c") != first


@pytest.mark.parametrize("mode", ["train", "evaluate"])
def test_bad_input_is_one_line_and_exit_status_2(tmp_path, mode, capfd):
    import importlib

    missing = tmp_path / "no_such_root"
    extra = [] if mode == "train" else [f"ckpt_path={tmp_path / 'absent.ckpt'}"]
    status = run_hydra_app(importlib.import_module(f"robustloc.training.{mode}").main,
                           f"data_root={missing}", *TINY, *SHORT, f"run_dir={tmp_path / 'run'}",
                           *extra, cwd=tmp_path,
                           name="robustloc-train" if mode == "train" else "robustloc-eval")
    err = capfd.readouterr().err
    assert status == 2, err[-2000:]
    assert "Traceback" not in err
    [line] = [x for x in err.splitlines() if "error:" in x]
    assert line.startswith(f"robustloc-{'train' if mode == 'train' else 'eval'}: error: ")
    assert str(missing) in line or "absent.ckpt" in line


def test_figures_false_writes_the_numbers_only(tiny_run, tmp_path):
    """debug=test sets figures=false: the TUM trajectories, the per-frame errors and
    results.json, no plot, curves or page (test_a_run_ends_with_its_table_beside_the_mean_pose_
    baseline draws them)."""
    assert OmegaConf.load(tiny_run / ".hydra" / "config.yaml").figures is False
    assert sorted(p.name for p in (tiny_run / "trajectories").iterdir()) == [
        f"{name}.{kind}" for name in ("test_a", "test_b")
        for kind in ("errors.csv", "gt.tum", "pred.tum")]
    assert not (tiny_run / "report.html").exists()
    assert (tiny_run / "results.json").is_file()
    # robustloc-report draws the page afterwards from the numbers alone.
    from robustloc.training.report import write_run_report

    copy = tmp_path / "run"
    shutil.copytree(tiny_run, copy, ignore=shutil.ignore_patterns("*.ckpt"))
    page = write_run_report(copy)
    assert page == copy / "report.html" and "test_a" in page.read_text()


def test_extra_tests_score_the_best_checkpoint_on_each_set(tiny_root, tmp_path):
    """An extra test set with the run's own test traversals gives the run's own test errors
    exactly (same checkpoint, same frames), in results.json and in its own trajectory folder."""
    run_dir = train_tiny_run(tiny_root, tmp_path / "run",
                             "extra_tests={again: {scene: synth_loop}}")
    results = json.loads((run_dir / "results.json").read_text())
    again = results["extra_tests"]["again"]
    assert again["test"] == pytest.approx(results["test"], rel=1e-6)
    assert set(again["test_per_sequence"]) == set(results["test_per_sequence"])
    assert sorted(p.name for p in (run_dir / "trajectories" / "again").glob("*.tum")) == sorted(
        p.name for p in (run_dir / "trajectories").glob("*.tum"))


def test_an_extra_test_naming_no_data_key_is_one_line(tiny_root, tmp_path):
    with pytest.raises(ValueError, match=r"extra_tests\.bad: colour not a key of data"):
        train_tiny_run(tiny_root, tmp_path / "run", "extra_tests={bad: {colour: red}}")


def test_the_seed_reaches_the_trainer_same_seed_same_weights_bit_for_bit(tiny_root, tmp_path):
    """What the cpu scale's seed dimension relies on: the seed override alone changes the
    trained weights, and repeating a seed repeats them exactly (at one thread count: another
    count sums in another order)."""
    def weights(name: str, seed: int) -> dict[str, torch.Tensor]:
        run_dir = train_tiny_run(tiny_root, tmp_path / name, f"seed={seed}", "test=false")
        best = json.loads((run_dir / "results.json").read_text())["best_ckpt"]
        return torch.load(best, map_location="cpu", weights_only=False)["state_dict"]

    a, again, other = weights("a", 0), weights("again", 0), weights("other", 1)
    assert a.keys() == again.keys() == other.keys()
    assert all(torch.equal(a[k], again[k]) for k in a)
    assert not all(torch.equal(a[k], other[k]) for k in a)


def test_results_record_the_host_and_the_median_position_constant(tiny_run, tiny_root):
    res = _results(tiny_run)
    assert res["host"]["torch_threads"] == torch.get_num_threads() >= 1
    assert res["host"]["cpu"] and res["host"]["cores"] >= 1
    # The image-blind constant: the coordinate-wise median training position (numpy here),
    # with the mean-pose baseline's rotation.
    train = np.concatenate([read_sequence(tiny_root / "synth_loop" / n).poses
                            for n in ("train_a", "train_b")])
    test = np.concatenate([read_sequence(tiny_root / "synth_loop" / n).poses
                           for n in ("test_a", "test_b")])
    gap = np.linalg.norm(test[:, :3, 3] - np.median(train[:, :3, 3], axis=0), axis=1)
    constant = res["constant"]["all"]
    assert constant["t_mean"] == pytest.approx(gap.mean(), rel=1e-9)
    assert constant["t_median"] == pytest.approx(np.median(gap), rel=1e-9)
    assert constant["r_median"] == pytest.approx(res["baseline"]["all"]["r_median"], rel=1e-12)


def test_results_name_the_trunk_file_and_its_hash(tiny_root, tmp_path):
    from torchvision.models import resnet18

    torch.manual_seed(0)
    file = tmp_path / "trunk.pth"
    torch.save(resnet18().state_dict(), file)
    run(_cfg(tiny_root, tmp_path / "init", "trainer.fast_dev_run=true", "model.backbone=resnet18",
             f"model.weights={file}"), overrides=[])
    want = hashlib.sha256(file.read_bytes()).hexdigest()
    assert _results(tmp_path / "init")["trunk"] == [{"file": str(file), "sha256": want}]
    run(_cfg(tiny_root, tmp_path / "scratch", "trainer.fast_dev_run=true",
             "model.backbone=resnet18"), overrides=[])
    assert _results(tmp_path / "scratch")["trunk"] == []
