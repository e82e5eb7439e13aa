"""One job of the Hydra apps (``robustloc-train``, ``robustloc-eval``), built from one config.

Training fits the model, then validates and tests the best checkpoint; evaluation validates and
tests a given checkpoint. Every run writes
``<run_dir>/results.json``::

    {"status": "ok" | "failed" | "preempted", "error": str | null, "overrides": [...],
     "val": {"t_mean", "t_median", "r_mean", "r_median", "recall_0.25m_2deg", ...},
     "test": {...} | null, "test_per_sequence": {sequence: {...}},
     "test_frames": {"scored": {sequence | "all": int}, "of": {sequence | "all": int}},
     "baseline" / "constant": {sequence | "all": {...}},  # mean pose / median-position pose,
                                                          # on the scored frames
     "extra_tests": {name: {"test", "test_per_sequence", "test_frames", "baseline"}},
     "host": {"cpu", "cores", "torch_threads", "gpu"},
     "trunk": [{"file", "sha256"}],  # the files the trunks' initial weights came from
     "best_ckpt": str | null,
     "last_ckpt": str | null, "rerun": str,  # with rerun=<out.rrd>
     ...}

and returns the validation metric ``monitor`` (for sweepers). In a multirun a failed job is
recorded as failed and the sweep goes on; a single run re-raises the error.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shlex
import signal
import sys
import threading
import traceback
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from filelock import FileLock, Timeout
from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
from hydra.types import RunMode
from hydra.utils import instantiate
from lightning.pytorch.callbacks import ModelCheckpoint, ProgressBar
from lightning.pytorch.trainer.states import TrainerStatus
from lightning.pytorch.utilities import rank_zero_info
from lightning.pytorch.utilities.rank_zero import rank_zero_only
from omegaconf import DictConfig, OmegaConf

from robustloc.atomic import atomic_write
from robustloc.data.layout import SceneNotFoundError
from robustloc.data.prepare.command import prepare_hint
from robustloc.host import host
from robustloc.inference import NonFiniteOutputError
from robustloc.inference.checkpoint import DATA_KEYS, checkpoint_config
from robustloc.inference.recording import import_rerun, record_test_trajectories
from robustloc.metrics import is_metric_key
from robustloc.training.callbacks import (
    LastCheckpointOnException,
    LatestCheckpoint,
    Preempted,
    preempting_signal,
)
from robustloc.training.checkpoint_io import CheckpointWriteError
from robustloc.training.console import quiet_lightning_logs
from robustloc.training.eval_config import with_checkpoint_config
from robustloc.training.mean_pose import scene_mean_pose_errors
from robustloc.training.report import REPORT_NAME, write_run_report
from robustloc.training.summary import format_run_summary

__all__ = ["Built", "RunDirLockedError", "build", "hydra_run", "resume_command", "run"]

#: Held by the job writing a run folder (``filelock``): a second job into it is refused.
RUN_LOCK = ".run.lock"


class RunDirLockedError(ValueError):
    """Another job writes into this run folder; the message is one line naming it."""


@contextlib.contextmanager
def _run_dir_lock(run_dir: Path) -> Any:
    """Hold ``<run_dir>/.run.lock`` (rank 0 only: every DDP process runs the same job) for the
    job, or raise :class:`RunDirLockedError` at once: two jobs in one folder would mix their
    checkpoints, metrics and results."""
    if rank_zero_only.rank != 0:
        yield
        return
    lock = FileLock(run_dir / RUN_LOCK, timeout=0)
    try:
        lock.acquire()
    except Timeout:
        raise RunDirLockedError(
            f"run_dir={run_dir}: another job is running in this folder (it holds "
            f"{run_dir / RUN_LOCK}); give this one another folder (hydra.run.dir=...)") from None
    try:
        yield
    finally:
        lock.release()


@contextlib.contextmanager
def _signals_stop_setup() -> Any:
    """Make SIGTERM raise :class:`Preempted` where nothing else handles it (building the
    objects, data setup before Lightning installs its own handler), so that the job records its
    status and removes its temporary files instead of dying where it stands. Inside ``fit``,
    ``validate`` and ``test`` Lightning's handler, which calls this one too, stops the job at
    the next step instead."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: Any) -> None:
        if signal.getsignal(signal.SIGTERM) is stop:
            raise Preempted(signum)

    previous = signal.signal(signal.SIGTERM, stop) if signal.getsignal(
        signal.SIGTERM) in (None, signal.SIG_DFL) else None
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)



def instantiate_node(node: DictConfig, **kwargs: Any) -> Any:
    """``instantiate`` with the constructor's own error (e.g. a ValueError naming the bad
    argument) instead of Hydra's wrapper around it."""
    try:
        return instantiate(node, _convert_="all", **kwargs)
    except InstantiationException as exc:
        if isinstance(exc.__cause__, Exception):
            raise exc.__cause__ from None
        raise


class Built:
    """Everything a run needs, instantiated from one config."""

    def __init__(self, cfg: DictConfig) -> None:
        self.datamodule: pl.LightningDataModule = instantiate_node(cfg.data)
        scheduler = instantiate_node(cfg.scheduler) if cfg.get("scheduler") else None
        self.module: pl.LightningModule = instantiate_node(
            cfg.module, model=instantiate_node(cfg.model), loss=instantiate_node(cfg.loss),
            optimizer=instantiate_node(cfg.optimizer), scheduler=scheduler,
        )
        # Every checkpoint then rebuilds its network alone (robustloc.inference.checkpoint).
        self.module.describe(
            OmegaConf.to_container(cfg.model, resolve=True),
            OmegaConf.to_container(cfg.loss, resolve=True) if cfg.get("loss") else None,
            {k: OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v
             for k in DATA_KEYS if (v := OmegaConf.select(cfg.data, k)) is not None})
        callbacks = [instantiate_node(node) for node in (cfg.get("callbacks") or {}).values()
                     if node is not None and node.get("_target_")]
        loggers = [instantiate_node(node) for node in (cfg.get("logger") or {}).values() if node]
        self.checkpoint = next((c for c in callbacks if isinstance(c, ModelCheckpoint)
                                and not isinstance(c, LatestCheckpoint)), None)
        self.latest = next((c for c in callbacks if isinstance(c, LatestCheckpoint)), None)
        extra: dict[str, Any] = {}
        if cfg.trainer.get("sync_batchnorm") and cfg.trainer.get("accelerator") == "cpu":
            # torch's SyncBatchNorm runs on GPUs only; CPU processes keep per-process statistics.
            rank_zero_info("robustloc: trainer.sync_batchnorm is off on the CPU (GPU only)")
            extra["sync_batchnorm"] = False
        self.trainer: pl.Trainer = instantiate_node(
            cfg.trainer, callbacks=callbacks, logger=loggers or False,
            enable_progress_bar=any(isinstance(c, ProgressBar) for c in callbacks), **extra,
        )


def build(cfg: DictConfig) -> Built:
    """Seed everything, then instantiate the datamodule, module, callbacks, loggers, trainer."""
    pl.seed_everything(cfg.seed, workers=True)
    return Built(cfg)


def _metrics(results: list[dict[str, Any]], prefix: str) -> dict[str, float]:
    """``{"t_mean": ..}`` from a Lightning ``validate``/``test`` result (``prefix/t_mean``)."""
    merged = {k: v for r in results for k, v in r.items()}
    return {k[len(prefix) + 1:]: float(v) for k, v in merged.items()
            if k.startswith(f"{prefix}/") and k.count("/") == 1 and k != f"{prefix}/loss"}


def _per_sequence(results: list[dict[str, Any]], prefix: str) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for r in results:
        for k, v in r.items():
            parts = k.split("/")
            if len(parts) == 3 and parts[0] == prefix and is_metric_key(parts[2]):
                out.setdefault(parts[1], {})[parts[2]] = float(v)
    return out


def check_checkpoint(path: str | Path) -> None:
    """Raise a one-line error unless ``path`` is a whole checkpoint file: ``torch.save`` writes
    a zip archive, so a zero-byte, truncated or foreign file lacks the archive's directory."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"ckpt_path={path}: checkpoint not found")
    if not zipfile.is_zipfile(path):
        size = path.stat().st_size
        raise ValueError(f"ckpt_path={path}: not a readable checkpoint ({size} bytes, not a "
                         "torch.save archive: empty, truncated or another kind of file)")


def _resolved(cfg: DictConfig) -> DictConfig:
    """``cfg`` resolved where it can be: outside a Hydra job its ``hydra:`` interpolations
    cannot be, and the config is then kept as composed."""
    try:
        return OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    except Exception:  # an unresolvable interpolation: the config as composed is still useful
        return cfg


def _extra_tests(cfg: DictConfig, built: Built, ckpt: str | None) -> dict[str, dict]:
    """Test ``ckpt`` on each of ``cfg.extra_tests`` (name -> keys replacing those of ``cfg.data``,
    e.g. ``{scene: synth_robotcar_hard}``: the same test traversals, perturbed), so that one
    training run answers for several test sets. Each gets its trajectories in
    ``trajectories/<name>/`` and ``{"test", "test_per_sequence", "test_frames", "baseline"}`` in
    the results."""
    out: dict[str, dict] = {}
    module = built.module
    main_dir = getattr(module, "trajectory_dir", None)
    try:
        for name, changes in cfg.extra_tests.items():
            data = OmegaConf.merge(cfg.data, changes)
            datamodule = instantiate_node(data)
            if main_dir is not None:
                module.trajectory_dir = str(Path(main_dir) / str(name))
            tested = built.trainer.test(module, datamodule=datamodule, ckpt_path=ckpt)
            out[str(name)] = {"test": _metrics(tested, "test"),
                              "test_per_sequence": _per_sequence(tested, "test"),
                              "test_frames": _test_frames(datamodule, module),
                              "baseline": _baseline(datamodule, module)}
    finally:
        if main_dir is not None:
            module.trajectory_dir = main_dir
    return out


def check_extra_tests(cfg: DictConfig) -> None:
    """Raise a one-line error, before any training, for an ``extra_tests`` entry that is not a
    mapping of existing data keys."""
    for name, changes in (cfg.get("extra_tests") or {}).items():
        if not isinstance(changes, DictConfig):
            raise ValueError(f"extra_tests.{name}: expected a mapping of data keys to replace "
                             f"(e.g. {{scene: ...}}), got {changes!r}")
        unknown = sorted(set(changes) - set(cfg.data))
        if unknown:
            raise ValueError(f"extra_tests.{name}: {', '.join(unknown)} not a key of data")


def _baseline(datamodule: Any, module: Any,
              position: str = "mean") -> dict[str, dict[str, float]] | None:
    """Mean-pose errors (``position``: robustloc.training.mean_pose.mean_pose's) of the test
    frames that ``module`` scored in its last ``test`` (None where the datamodule has no such
    split)."""
    names = ("root", "scene", "train_sequences", "test_sequences")
    if not all(getattr(datamodule, n, None) for n in names):
        return None
    return scene_mean_pose_errors(datamodule.root, datamodule.scene,
                                  list(datamodule.train_sequences),
                                  list(datamodule.test_sequences), position,
                                  getattr(module, "scored_frames", None))


def _test_frames(datamodule: Any, module: Any) -> dict[str, dict[str, int]]:
    """``{"scored": {sequence: frames}, "of": {sequence: frames}}``: how many frames of each test
    sequence the last ``test`` scored (``trainer.limit_test_batches`` can stop it early), out of
    how many, with their sums under ``"all"``."""
    dataset = getattr(datamodule, "test_dataset", None)
    sequences = list(getattr(dataset, "sequences", []))
    scored_frames = getattr(module, "scored_frames", {})
    of = {s.name: len(s) for s in sequences}
    scored = {name: len(scored_frames.get(name, ())) for name in of}
    return {"scored": {**scored, "all": sum(scored.values())},
            "of": {**of, "all": sum(of.values())}}


def _saved_last(built: Built | None) -> str | None:
    """The ``last.ckpt`` that the periodic or the on-exception callback wrote, if any."""
    if built is None:
        return None
    paths = [c.ckpt_path(built.trainer) for c in built.trainer.callbacks
             if isinstance(c, LastCheckpointOnException)]
    if built.latest is not None and built.latest.last_model_path:
        paths.insert(0, Path(built.latest.last_model_path))
    return next((str(p) for p in paths if Path(p).is_file()), None)


def _as_raised_in_worker(exc: BaseException) -> BaseException:
    """The error a DataLoader worker raised, as it raised it: torch raises it again in the main
    process with the worker's whole traceback in its message (``Caught <type> in DataLoader
    worker process <k>. Original Traceback ...``), whose last line is the worker's own."""
    message = str(exc)
    if "\nOriginal Traceback" not in message:
        return exc
    own = message.strip().splitlines()[-1].split(": ", 1)[-1]
    try:
        return type(exc)(own)
    except Exception:  # a type that takes other arguments keeps torch's message
        return exc


def _describe(exc: BaseException, trainer: pl.Trainer | None) -> str:
    if isinstance(exc, SystemExit | KeyboardInterrupt) and (
            trainer is None or trainer.state.status == TrainerStatus.INTERRUPTED):
        return "interrupted (KeyboardInterrupt / Ctrl-C)"
    return f"{type(exc).__name__}: {exc}"


def resume_command(overrides: Sequence[str], ckpt: str | Path, run_dir: str | Path,
                   config_dir: str | None = None) -> str:
    """The ``robustloc-train`` command line that resumes a run with ``overrides`` from ``ckpt``
    in its own folder ``run_dir`` (``--config-dir`` where the run read a sweep config from one)."""
    kept = [o for o in overrides if o.split("=", 1)[0].lstrip("+~") not in ("ckpt_path",
                                                                              "hydra.run.dir")]
    head = ["robustloc-train", *(["--config-dir", config_dir] if config_dir else [])]
    return shlex.join([*head, *kept, f"ckpt_path={ckpt}", f"hydra.run.dir={run_dir}"])


def _config_dir() -> str | None:
    """The ``--config-dir`` of the current Hydra job, if it was given one."""
    if not HydraConfig.initialized():
        return None
    for source in HydraConfig.get().runtime.config_sources:
        if source.provider == "command-line" and source.schema == "file":
            return str(source.path)
    return None


def _checkpoint_step(path: str | Path) -> int | None:
    """The ``global_step`` a Lightning checkpoint was saved at (read through a memory map), or
    None for a file without one (weights only)."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception:  # not loadable as plain data: Lightning's own loading reports it
        return None
    step = ckpt.get("global_step") if isinstance(ckpt, dict) else None
    return int(step) if isinstance(step, int) else None


def _previous_results(run_dir: Path) -> dict[str, Any] | None:
    try:
        previous = json.loads((run_dir / "results.json").read_text())
    except (OSError, ValueError):
        return None
    return previous if isinstance(previous, dict) else None


def _write_results(run_dir: Path, results: dict[str, Any]) -> None:
    """``results.json``, atomically; a failed write (a full disk) is one line, not a second
    error on top of the job's own."""
    path = run_dir / "results.json"
    try:
        atomic_write(path, json.dumps(results, indent=2) + "\n")
    except OSError as exc:
        print(f"robustloc: {path}: cannot write the results ({exc.strerror or exc}); the job's "
              f"status was {results['status']}" + (f" ({results['error']})" if results["error"]
                                                    else ""), file=sys.stderr, flush=True)


def _tested_checkpoint(best: str | None, last: str | None) -> str | None:
    """The checkpoint to test after ``fit``: the best one, or the latest state when the best
    that the resumed state names is gone (a folder copied without it, a file deleted)."""
    if best and not Path(best).is_file():
        if rank_zero_only.rank == 0:
            print(f"robustloc: the best checkpoint {best} is missing; validating and testing "
                  f"the latest state {last} instead", flush=True)
        return last
    return best


def run(cfg: DictConfig, overrides: Sequence[str] = (), mode: str = "train",
        raise_errors: bool = True) -> float:
    """Run one job (``mode`` "train": fit + validate/test the best checkpoint; "eval":
    validate/test ``cfg.ckpt_path``), write ``<cfg.run_dir>/results.json`` and return the
    validation metric ``cfg.monitor`` (``inf`` for a failed job when not ``raise_errors``).

    The job holds the run folder's lock (:data:`RUN_LOCK`): a second job into the same folder
    is refused. Resuming a run whose training had finished (``ckpt_path`` at its last step)
    trains nothing: when its ``results.json`` says ``ok`` there is nothing left to do and the
    folder is left as it is; otherwise (stopped during its final test) it validates and tests.
    """
    quiet_lightning_logs()
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    with _run_dir_lock(run_dir), _signals_stop_setup():
        return _run_locked(cfg, run_dir, overrides, mode, raise_errors)


def trunk_provenance(module: torch.nn.Module) -> list[dict[str, str]]:
    """``[{"file", "sha256"}]`` of every file a trunk of ``module`` took its initial weights
    from (empty from scratch): the same ``model.weights=synthetic`` names a file that each
    machine makes for itself, and the hash says which."""
    import hashlib

    from robustloc.models.backbone import ResNetBackbone

    files = sorted({str(m.weights_file) for m in module.modules()
                    if isinstance(m, ResNetBackbone) and m.weights_file is not None})
    out = []
    for file in files:
        with open(file, "rb") as f:
            out.append({"file": file, "sha256": hashlib.file_digest(f, "sha256").hexdigest()})
    return out


def _run_locked(cfg: DictConfig, run_dir: Path, overrides: Sequence[str], mode: str,
                raise_errors: bool) -> float:
    results: dict[str, Any] = {"status": "failed", "error": None, "overrides": list(overrides),
                               "mode": mode, "val": {}, "test": None, "test_per_sequence": {},
                               "best_ckpt": None, "last_ckpt": None, "run_dir": str(run_dir),
                               "host": host()}
    previous = _previous_results(run_dir)
    built: Built | None = None
    write = True
    try:
        if mode == "eval" and not cfg.get("ckpt_path"):
            raise ValueError("robustloc-eval needs ckpt_path=<path of a .ckpt file>")
        start_step = None
        if cfg.get("ckpt_path"):
            check_checkpoint(cfg.ckpt_path)
            if mode == "train":
                start_step = _checkpoint_step(cfg.ckpt_path)
        check_extra_tests(cfg)
        if cfg.get("rerun"):
            import_rerun()  # before any training: a missing extra is a one-line error now
        if mode == "eval":
            saved, source = checkpoint_config(cfg.ckpt_path, required=False)
            results["training_config"] = source
            if saved is not None:
                cfg = with_checkpoint_config(cfg, overrides, saved)
                print(f"robustloc-eval: network, loss and window of {source}, command-line "
                      "overrides on top", flush=True)
        resolved = _resolved(cfg)
        atomic_write(run_dir / "config.yaml", OmegaConf.to_yaml(resolved))
        built = build(cfg)
        results["trunk"] = trunk_provenance(built.module)
        config_dir = _config_dir()
        for callback in built.trainer.callbacks:
            if isinstance(callback, LastCheckpointOnException):
                callback.resume_command = lambda ckpt: resume_command(overrides, ckpt, run_dir,
                                                                      config_dir)
        for logger in built.trainer.loggers:
            # Each Lightning logger flattens or nests the config as its backend wants.
            logger.log_hyperparams(OmegaConf.to_container(resolved))
        trainer, module, datamodule = built.trainer, built.module, built.datamodule
        if mode == "train":
            trainer.fit(module, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
            results["last_ckpt"] = _saved_last(built) or (
                str(cfg.ckpt_path) if start_step is not None else None)
            if start_step is not None and trainer.global_step == start_step:
                if previous is not None and previous.get("status") == "ok":
                    print(f"robustloc-train: {cfg.ckpt_path} is the state of a finished run "
                          f"(step {start_step}) and {run_dir}/results.json holds its results: "
                          "nothing left to do", flush=True)
                    write = False
                    results = previous
                    return float((results.get("val") or {}).get(
                        cfg.monitor.split("/", 1)[-1], math.inf))
                print(f"robustloc-train: {cfg.ckpt_path}: training had finished (step "
                      f"{start_step}); validating and testing its best checkpoint", flush=True)
            best = built.checkpoint.best_model_path if built.checkpoint else ""
            ckpt = _tested_checkpoint(best or None, results["last_ckpt"])
        else:
            ckpt = str(cfg.ckpt_path)
        results["best_ckpt"] = ckpt
        try:
            validated = trainer.validate(module, datamodule=datamodule, ckpt_path=ckpt)
        except RuntimeError as exc:  # load_state_dict's report of keys or shapes that differ
            if "state_dict" not in str(exc):
                raise
            first = str(exc).strip().splitlines()[0]
            raise ValueError(f"ckpt_path={ckpt}: the weights do not fit the network of this "
                             f"config ({first})") from None
        results["val"] = _metrics(validated, "val")
        results["train_frames_kept"] = dict(getattr(datamodule, "kept", {}) or {})
        if mode == "eval" or cfg.get("test", True):
            tested = trainer.test(module, datamodule=datamodule, ckpt_path=ckpt)
            results["test"] = _metrics(tested, "test")
            results["test_per_sequence"] = _per_sequence(tested, "test")
            results["test_frames"] = _test_frames(datamodule, module)
            results["baseline"] = _baseline(datamodule, module)
            results["constant"] = _baseline(datamodule, module, "median")
            if cfg.get("rerun"):
                folder = getattr(module, "trajectory_dir", None) or run_dir / "trajectories"
                results["rerun"] = str(record_test_trajectories(
                    cfg.rerun, folder, cfg.data.get("root"), cfg.data.get("scene")))
            if cfg.get("extra_tests"):
                results["extra_tests"] = _extra_tests(cfg, built, ckpt)
        results["status"] = "ok"
    except NonFiniteOutputError as exc:
        where = results["best_ckpt"] or cfg.get("ckpt_path") or "the trained network"
        error = ValueError(f"ckpt_path={where}: {exc}")
        results["error"] = f"ValueError: {error}"
        if raise_errors:
            raise error from None
        print(f"robustloc: job failed ({results['error']}); recorded in {run_dir}/results.json",
              flush=True)
    except BaseException as exc:
        preempted = preempting_signal(exc)
        if preempted is not None:
            results["status"] = "preempted"
            results["error"] = (f"preempted by {preempted.name} at step "
                                f"{built.trainer.global_step if built else 0}")
            results["last_ckpt"] = _saved_last(built) or results["last_ckpt"]
            print(f"robustloc: {results['error']}; recorded in {run_dir}/results.json",
                  flush=True)
            # A preempted job must not look like a finished one to a scheduler: 128 + signal.
            raise SystemExit(128 + preempted) from None
        raised, exc = exc, _as_raised_in_worker(exc)
        results["error"] = _describe(exc, built.trainer if built else None)
        results["traceback"] = traceback.format_exc()
        results["last_ckpt"] = _saved_last(built)
        if raise_errors or not isinstance(exc, Exception):
            if exc is raised:
                raise
            raise exc from raised
        print(f"robustloc: job failed ({results['error']}); recorded in {run_dir}/results.json",
              flush=True)
    finally:
        # Under DDP every process runs this job; the first one reports it.
        if rank_zero_only.rank == 0 and write:
            _write_results(run_dir, results)
    if results["status"] == "ok" and rank_zero_only.rank == 0:
        if cfg.get("figures", True):
            _write_report(run_dir)
        else:  # an earlier run's page in this folder would show other numbers
            (run_dir / REPORT_NAME).unlink(missing_ok=True)
        name = str(cfg.model.get("_target_", "model")).rsplit(".", 1)[-1]
        print("\n" + format_run_summary(results, name), flush=True)
    if not cfg.get("monitor"):  # no validation split: nothing for a sweeper to compare
        return math.inf
    return float(results["val"].get(cfg.monitor.split("/", 1)[-1], math.inf))


def _write_report(run_dir: Path) -> None:
    """The run's page (``robustloc-report``); the results are saved already, so a page that
    cannot be written is one line of warning, not a failed run."""
    try:
        write_run_report(run_dir)
    except Exception as exc:  # any failure of the page leaves the finished run as it is
        print(f"robustloc: report page not written ({type(exc).__name__}: {exc})", flush=True)


#: Errors that bad input raises (a missing file, a malformed value): a single run reports them in
#: one line and exits 2; anything else is a bug and keeps its traceback.
USER_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError,
               PermissionError)


def hydra_run(cfg: DictConfig, mode: str) -> float:
    """``run`` with the overrides and run/multirun mode of the current Hydra job.

    A single run stopped by bad input (:data:`USER_ERRORS`) prints ``<command>: error: <what>``
    on one line and exits with status 2 (``HYDRA_FULL_ERROR=1`` shows the traceback instead); a
    checkpoint that cannot be written ends the command with one line naming the file (exit
    status 1)."""
    hydra_cfg = HydraConfig.get()
    try:
        return run(cfg, overrides=list(hydra_cfg.overrides.task), mode=mode,
                   raise_errors=hydra_cfg.mode != RunMode.MULTIRUN)
    except CheckpointWriteError as exc:
        # The message names the file; a traceback through Lightning's loops adds nothing.
        raise SystemExit(f"robustloc: {exc}") from None
    except USER_ERRORS as exc:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        command = "robustloc-train" if mode == "train" else "robustloc-eval"
        message = " ".join(str(exc).split())
        if isinstance(exc, SceneNotFoundError):
            message += f"; {prepare_hint(exc.scene, exc.root)}"
        print(f"{command}: error: {message} (HYDRA_FULL_ERROR=1 shows the traceback)",
              file=sys.stderr, flush=True)
        sys.exit(2)
