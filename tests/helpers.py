"""Builders of small on-disk fixtures shared by the test modules (imported as ``tests.helpers``)."""

from __future__ import annotations

import json
import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import yaml
from PIL import Image
from scipy.spatial.transform import Rotation

from robustloc.data.layout import image_path, is_complete, read_sequence, write_sequence_meta
from robustloc.data.poses import write_prepared_poses
from robustloc.metrics import AUC_BOUNDS, REPORTED_THRESHOLDS, PoseErrors
from robustloc.training.mean_pose import scene_mean_pose_errors
from robustloc.trajectory import write_tum


def write_tiny_scene(root: Path, frames: int = 24) -> Path:
    """A tiny prepared ``synth_loop`` (the contract's sequence names): 32 px images whose
    colour follows the heading, camera-to-world poses on UTM-scale circles."""
    for k, name in enumerate(["train_a", "train_b", "test_a", "test_b"]):
        seq = root / "synth_loop" / name
        if is_complete(seq):
            continue
        angle = 2 * np.pi * np.arange(frames) / frames + 0.05 * k
        stamps = 1_400_000_000_000_000 + 10**9 * k + 100_000 * np.arange(frames, dtype=np.int64)
        poses = np.tile(np.eye(4), (frames, 1, 1))
        poses[:, 0, 3] = 5_736_000 + 40 * np.cos(angle)
        poses[:, 1, 3] = 620_000 + 40 * np.sin(angle)
        poses[:, 2, 3] = 110.0
        yaw = angle + np.pi / 2
        poses[:, 0, 0], poses[:, 0, 1] = np.cos(yaw), -np.sin(yaw)
        poses[:, 1, 0], poses[:, 1, 1] = np.sin(yaw), np.cos(yaw)
        ramp = np.linspace(0, 1, 32)[None, :, None]
        for a, stamp in zip(angle, stamps, strict=True):
            colour = 127 + 100 * np.array([np.cos(a), np.sin(a), 0.0])
            image = np.broadcast_to(colour * ramp + 30, (32, 32, 3)).astype(np.uint8)
            path = image_path(seq, stamp)
            path.parent.mkdir(parents=True, exist_ok=True)
            Image.fromarray(image).save(path)
        write_prepared_poses(seq / "poses.txt", stamps, poses)
        write_sequence_meta(seq, {"source": "test", "image_size": [32, 32], "camera": None})
    return root



def write_run(
    sweeps: Path,
    sweep: str,
    overrides: dict[str, str],
    *,
    scale: str = "smoke",
    test: dict[str, float] | None = None,
    status: str = "ok",
    error: str | None = None,
    raw: str | None = None,
    finished: bool = True,
    mtime: float = 1_000_000.0,
    subdir: str | None = None,
    extra: dict | None = None,
) -> Path:
    """A run folder ``<sweeps>/<sweep>/<k=v,...>`` with ``.hydra/overrides.yaml`` and (if
    ``finished``) ``results.json`` in the training app's format (``extra``: more of its keys,
    e.g. ``host`` and ``constant``), or ``raw`` text instead."""
    items = [f"{k}={v}" for k, v in sorted(overrides.items())]
    run_dir = sweeps / sweep / (subdir or ",".join(items))
    (run_dir / ".hydra").mkdir(parents=True)
    lines = [f"- {item}" for item in items] + [f"- +sweep={scale}/{sweep}"]
    (run_dir / ".hydra" / "overrides.yaml").write_text("\n".join(lines) + "\n")
    if finished:
        results = {
            "status": status,
            "error": error,
            "overrides": items + [f"+sweep={scale}/{sweep}"],
            "val": {"t_median": 1.0},
            "test": test,
            "best_ckpt": None,
            **(extra or {}),
        }
        (run_dir / "results.json").write_text(raw if raw is not None else json.dumps(results))
        os.utime(run_dir / "results.json", (mtime, mtime))
    return run_dir


def errors(t_mean: float, r_mean: float, t_median: float = 0.0, r_median: float = 0.0) -> dict:
    return {"t_mean": t_mean, "r_mean": r_mean, "t_median": t_median, "r_median": r_median}




TINY_TRAINING = ["debug=test", "trainer.max_epochs=1", "trainer.limit_train_batches=2",
                 "trainer.limit_val_batches=1", "trainer.num_sanity_val_steps=0"]
"""Two training steps of a tiny RobustLoc, tested on the whole test split."""


def train_tiny_run(root: Path, run_dir: Path, *overrides: str) -> Path:
    """Train and test a tiny RobustLoc on the prepared ``root`` (``robustloc-train``'s job, run
    in-process) and save its config as a Hydra run does (``.hydra/config.yaml``, which the
    checkpoint-loading commands look for); returns ``run_dir``."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from robustloc.training.configs import CONFIG_DIR
    from robustloc.training.run import run

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("config", overrides=[f"data_root={root}", *TINY_TRAINING, *overrides,
                                           f"run_dir={run_dir}"])
    run(cfg)
    (run_dir / ".hydra").mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, run_dir / ".hydra" / "config.yaml")
    return run_dir


def run_hydra_app(main: Callable[[], object], *args: str, cwd: Path,
                  name: str = "robustloc-train") -> int:
    """A ``@hydra.main`` app run in this process as its console script ``name`` runs it from
    the folder ``cwd`` (``sys.argv`` = ``args``, ``HYDRA_FULL_ERROR=0``): its exit status, as
    ``sys.exit(main())`` gives it (an int as it is, ``None`` 0, anything else printed to stderr
    with status 1; the same for a ``SystemExit``'s code).

    A Hydra job configures process-wide state that a console script's process would take with
    it when it ends: the logging handlers (a file handler on the run folder's log), environment
    variables (Lightning's seed), torch's thread count and deterministic mode, the working
    folder and the global Hydra instance. All of it is put back, so that the next test starts
    as this one did."""
    import logging

    from hydra.core.global_hydra import GlobalHydra

    def every_logger():
        named = logging.Logger.manager.loggerDict.items()
        return [(key, lg) for key, lg in [("", logging.getLogger()), *named]
                if isinstance(lg, logging.Logger)]

    loggers = {key: (lg.level, list(lg.handlers), lg.propagate, lg.disabled)
               for key, lg in every_logger()}
    environ, argv, here = dict(os.environ), sys.argv, os.getcwd()
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    os.environ["HYDRA_FULL_ERROR"] = "0"
    sys.argv = [name, *args]
    os.chdir(cwd)
    try:
        code = main()
    except SystemExit as done:
        code = done.code
    finally:
        sys.argv = argv
        os.chdir(here)
        for key in set(os.environ) - set(environ):
            del os.environ[key]
        os.environ.update({k: v for k, v in environ.items() if os.environ.get(k) != v})
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)
        GlobalHydra.instance().clear()
        for key, lg in every_logger():
            level, handlers, propagate, disabled = loggers.get(key, (logging.NOTSET, [], True,
                                                                    False))
            for handler in set(lg.handlers) - set(handlers):
                handler.close()
            lg.setLevel(level)
            lg.handlers[:] = handlers
            lg.propagate, lg.disabled = propagate, disabled
    if code is None or isinstance(code, int):
        return code or 0
    print(code, file=sys.stderr)  # what the interpreter prints as it exits
    return 1


def stderr_lines(capfd, caplog, level: int = logging.WARNING) -> list[str]:
    """What a console script's process would have shown on stderr, from an in-process call:
    the captured file-descriptor output and the log records at ``level`` or above (pytest's
    log capture takes records that the process's root handler would have printed)."""
    err = capfd.readouterr().err.splitlines()
    logged = [r.getMessage() for r in caplog.records if r.levelno >= level]
    caplog.clear()
    return err + logged


REPORT_SEQUENCES = ("test_a", "test_b")


def write_report_run(root: Path, run_dir: Path, seed: int = 0) -> dict:
    """A finished run folder over the tiny scene: estimates = ground truth + known noise, the
    TUM files, config.yaml (data root and scene) and results.json as the training app writes
    it (every family's recall, the areas, the mean-pose baseline). Returns the results."""
    rng = np.random.default_rng(seed)
    scoring = {"thresholds": REPORTED_THRESHOLDS, "auc_bounds": AUC_BOUNDS,
               "sync_on_compute": False}
    overall, per_sequence = PoseErrors(**scoring), {}
    for name in REPORT_SEQUENCES:
        seq = read_sequence(root / "synth_loop" / name)
        gt_t = seq.poses[:, :3, 3]
        gt_q = Rotation.from_matrix(seq.poses[:, :3, :3]).as_quat(scalar_first=True)
        pred_t = gt_t + rng.normal(scale=[3.0, 3.0, 0.2], size=gt_t.shape)
        noise = Rotation.from_rotvec(rng.normal(scale=0.04, size=(len(seq), 3)))
        pred_q = (Rotation.from_quat(gt_q, scalar_first=True) * noise).as_quat(
            scalar_first=True, canonical=True)
        write_tum(run_dir / "trajectories" / f"{name}.gt.tum", seq.timestamps, gt_t, gt_q, 1e-6)
        write_tum(run_dir / "trajectories" / f"{name}.pred.tum", seq.timestamps, pred_t, pred_q,
                  1e-6)
        tensors = [torch.from_numpy(a) for a in (pred_t, pred_q, gt_t, gt_q)]
        metric = PoseErrors(**scoring)
        metric.update(*tensors)
        overall.update(*tensors)
        per_sequence[name] = {k: float(v) for k, v in metric.compute().items()}
    results = {"status": "ok", "error": None, "overrides": [], "mode": "train", "val": {},
               "test": {k: float(v) for k, v in overall.compute().items()},
               "test_per_sequence": per_sequence, "best_ckpt": None, "run_dir": str(run_dir),
               "baseline": scene_mean_pose_errors(root, "synth_loop", ["train_a", "train_b"],
                                                  list(REPORT_SEQUENCES))}
    config = {"model": {"_target_": "robustloc.models.RobustLoc"},
              "data": {"root": str(root), "scene": "synth_loop",
                       "test_sequences": list(REPORT_SEQUENCES)}}
    (run_dir / "config.yaml").write_text(yaml.safe_dump(config))
    (run_dir / "results.json").write_text(json.dumps(results, indent=2))
    return results


def read_rrd_poses(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(frames (N,), t (N, 3) metres, q (N, 4) (w, x, y, z))`` of the ``Transform3D`` poses
    logged at ``entity`` of a rerun recording, read back with rerun's own reader; positions
    are the logged ones plus the recording's ``origin`` (robustloc.inference.recording)."""
    from rerun.chunk import RrdReader

    origin, rows = None, []
    for chunk in RrdReader(path).stream():
        data = chunk.to_record_batch().to_pydict()
        if chunk.entity_path == "/world" and "origin" in data:
            origin = np.asarray(data["origin"][0], dtype=np.float64)
        if chunk.entity_path == entity and "Transform3D:translation" in data:
            rows += [(f, t[0], q[0]) for f, t, q in zip(
                data["frame"], data["Transform3D:translation"], data["Transform3D:quaternion"],
                strict=True)]
    assert origin is not None, f"{path}: no origin"
    rows.sort(key=lambda r: r[0])
    q = np.array([r[2] for r in rows], dtype=np.float64).reshape(-1, 4)
    return (np.array([r[0] for r in rows]), origin + np.array([r[1] for r in rows]).reshape(-1, 3),
            q[:, [3, 0, 1, 2]])


def count_rrd_rows(path: Path, entity: str, column: str) -> int:
    """Rows of ``column`` logged at ``entity`` of a rerun recording (rerun's own reader)."""
    from rerun.chunk import RrdReader

    return sum(chunk.num_rows for chunk in RrdReader(path).stream()
               if chunk.entity_path == entity and column in chunk.to_record_batch().schema.names)
