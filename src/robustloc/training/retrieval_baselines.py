"""The retrieval baselines of ``robustloc-retrieval`` (:mod:`robustloc.training.retrieval`):
the pose of the nearest training frame by trunk descriptor, or by true position (the oracle).

:func:`run` evaluates one composed ``retrieval`` config and writes ``<run_dir>/results.json``;
:func:`evaluate`, :func:`descriptors`, :func:`nearest_descriptor_poses` and :func:`oracle_poses`
are its steps.
"""

from __future__ import annotations

import json
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from robustloc.atomic import atomic_write
from robustloc.data.dataset import WindowDataset
from robustloc.data.transforms import FrameTransform
from robustloc.geometry import matrix_to_quaternion
from robustloc.host import host
from robustloc.inference.checkpoint import checkpoint_config
from robustloc.metrics import PoseErrors
from robustloc.models.backbone import ResNetBackbone
from robustloc.training.eval_config import with_checkpoint_config
from robustloc.training.mean_pose import scene_mean_pose_errors
from robustloc.training.run import check_extra_tests, instantiate_node

__all__ = [
    "descriptors",
    "evaluate",
    "nearest_descriptor_poses",
    "oracle_poses",
    "pose_errors",
    "run",
]


def nearest_descriptor_poses(database: torch.Tensor, database_poses: np.ndarray,
                             queries: torch.Tensor) -> np.ndarray:
    """Poses ``(Q, 4, 4)`` of the database entries whose descriptors ``database (D, C)`` have
    the largest cosine similarity with each query descriptor ``queries (Q, C)``."""
    if database.shape[0] != len(database_poses) or database.shape[0] == 0:
        raise ValueError(f"retrieval: {database.shape[0]} database descriptors for "
                         f"{len(database_poses)} poses (a non-empty database is needed)")
    similarity = nn.functional.normalize(queries, dim=-1) @ nn.functional.normalize(
        database, dim=-1).T
    return np.asarray(database_poses)[similarity.argmax(dim=-1).cpu().numpy()]


def oracle_poses(database_poses: np.ndarray, query_poses: np.ndarray) -> np.ndarray:
    """Poses ``(Q, 4, 4)`` of the database poses ``(D, 4, 4)`` nearest in position to each true
    query pose ``(Q, 4, 4)`` (positions compared in float64)."""
    db = torch.from_numpy(np.asarray(database_poses, dtype=np.float64)[:, :3, 3])
    q = torch.from_numpy(np.asarray(query_poses, dtype=np.float64)[:, :3, 3])
    return np.asarray(database_poses)[torch.cdist(q, db).argmin(dim=-1).numpy()]


def pose_errors(pred_poses: np.ndarray, true_poses: np.ndarray) -> dict[str, float]:
    """``t_mean``, ``t_median`` (metres), ``r_mean``, ``r_median`` (degrees) of camera-to-world
    predictions ``(M, 4, 4)`` against the truth ``(M, 4, 4)``."""
    pred = torch.from_numpy(np.asarray(pred_poses, dtype=np.float64))
    true = torch.from_numpy(np.asarray(true_poses, dtype=np.float64))
    metric = PoseErrors(sync_on_compute=False)
    metric.update(pred[:, :3, 3], matrix_to_quaternion(pred[:, :3, :3]), true[:, :3, 3],
                  matrix_to_quaternion(true[:, :3, :3]))
    return {k: float(v) for k, v in metric.compute().items()}


@torch.no_grad()
def descriptors(backbone: ResNetBackbone, dataset: WindowDataset, batch_size: int = 32,
                num_workers: int = 0, label: str | None = None) -> torch.Tensor:
    """Global average pooled stage-4 maps ``(M, C4)`` (float32, CPU) of the centre frames of
    ``dataset``'s items, in item order, the backbone in eval mode on its own device. With a
    ``label``, a line saying what is described and a progress bar (on a terminal)."""
    device = next(backbone.parameters()).device
    was_training = backbone.training
    backbone.eval()
    out = []
    loader = DataLoader(dataset, batch_size=batch_size, num_workers=num_workers)
    if label is not None:
        print(f"robustloc-retrieval: describing the {len(dataset)} {label}", flush=True)
        loader = tqdm(loader, desc=label, unit="batch", leave=False, disable=None)
    for batch in loader:
        frames = batch["images"][:, batch["images"].shape[1] // 2].to(device)
        out.append(backbone.run(frames, 0, 4).mean(dim=(-2, -1)).float().cpu())
    backbone.train(was_training)
    return torch.cat(out) if out else torch.zeros(0, backbone.channels[4])


def frame_dataset(datamodule: Any, dataset: WindowDataset) -> WindowDataset:
    """The frames of ``dataset``'s split, one per item: windows of one frame, with the
    evaluation transform (no augmentation)."""
    transform = FrameTransform(datamodule.image_size, datamodule.crop_size,
                               datamodule.augmentation, False, datamodule.noise_std)
    return WindowDataset(dataset.sequences, datamodule.stats, transform, 1,
                         1, False, dataset.ranges)


def split_poses(dataset: WindowDataset) -> tuple[np.ndarray, np.ndarray]:
    """Raw poses ``(M, 4, 4)`` and sequence indices ``(M,)`` of the frames of a split."""
    poses = [seq.poses[r.start:r.stop] for seq, r in zip(dataset.sequences, dataset.ranges,
                                                         strict=True)]
    ids = [np.full(len(r), k) for k, r in enumerate(dataset.ranges)]
    if not poses:
        return np.zeros((0, 4, 4)), np.zeros(0, dtype=np.int64)
    return np.concatenate(poses), np.concatenate(ids)


def _database_key(datamodule: Any) -> tuple:
    """What the database descriptors depend on: the training frames and the evaluation
    transform."""
    train = datamodule.train_dataset
    frames = tuple((str(seq.path.resolve()), r.start, r.stop)
                   for seq, r in zip(train.sequences, train.ranges, strict=True))
    return frames, datamodule.image_size, datamodule.crop_size, datamodule.noise_std


def evaluate(datamodule: Any, backbone: ResNetBackbone | None, batch_size: int = 32,
             databases: dict | None = None) -> dict[str, Any]:
    """Retrieval (with ``backbone``) or oracle retrieval (``backbone=None``) errors of the
    validation split and the test sequences of a set-up :class:`PoseDataModule`:
    ``{"val": {...}, "test": {...}, "test_per_sequence": {name: {...}}}``.

    ``databases`` (filled in place) keeps the training frames' descriptors across calls, so that
    test sets sharing the training frames (a scene's perturbed copies) describe them once."""
    datamodule.setup()
    db_poses, _ = split_poses(datamodule.train_dataset)
    if backbone is not None:
        workers = datamodule.num_workers
        databases = {} if databases is None else databases
        key = _database_key(datamodule)
        if key not in databases:
            databases[key] = descriptors(
                backbone, frame_dataset(datamodule, datamodule.train_dataset), batch_size,
                workers, "training frames (the database)")
        db_desc = databases[key]
    out: dict[str, Any] = {"val": {}, "test": None, "test_per_sequence": {}}
    for split in ("val", "test"):
        dataset = getattr(datamodule, f"{split}_dataset")
        true, ids = split_poses(dataset)
        if len(true) == 0:
            continue
        if backbone is None:
            pred = oracle_poses(db_poses, true)
        else:
            queries = descriptors(backbone, frame_dataset(datamodule, dataset), batch_size,
                                  workers, f"{split} frames")
            pred = nearest_descriptor_poses(db_desc, db_poses, queries)
        out[split] = pose_errors(pred, true)
        if split == "test":
            out["test_per_sequence"] = {
                name: pose_errors(pred[ids == k], true[ids == k])
                for k, name in enumerate(dataset.sequence_names) if (ids == k).any()
            }
            counts = {name: int((ids == k).sum()) for k, name in enumerate(dataset.sequence_names)}
            counts["all"] = int(len(ids))
            out["test_frames"] = {"scored": counts, "of": dict(counts)}
    return out


def _checkpoint_file(ckpt_path: str) -> Path:
    """``ckpt_path`` itself, or for a run folder the best checkpoint its ``results.json`` names."""
    path = Path(ckpt_path)
    results = path / "results.json"
    if path.is_dir():
        if not results.is_file():
            raise FileNotFoundError(f"ckpt_path: {path} is a folder without results.json "
                                    "(expected a .ckpt or a training run folder)")
        best = json.loads(results.read_text()).get("best_ckpt")
        if not best:
            raise ValueError(f"ckpt_path: {results} names no best checkpoint (did the run "
                             "finish?)")
        return Path(best)
    return path


def _checkpoint_backbone(cfg: DictConfig, ckpt_path: str) -> ResNetBackbone:
    path = _checkpoint_file(ckpt_path)
    if not path.is_file():
        raise FileNotFoundError(f"ckpt_path: {path} does not exist (expected a robustloc .ckpt)")
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    state = {k[len("model."):]: v for k, v in ckpt.get("state_dict", {}).items()
             if k.startswith("model.")}
    if not state:
        raise ValueError(f"ckpt_path: {path} holds no 'model.*' weights (not a robustloc "
                         "checkpoint)")
    model = instantiate_node(cfg.model)
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0]
        raise ValueError(f"ckpt_path: {path} does not fit model={cfg.model._target_}: {first}"
                         ) from None
    if not isinstance(getattr(model, "backbone", None), ResNetBackbone):
        raise ValueError(f"ckpt_path: {type(model).__name__} has no ResNet 'backbone' to take "
                         "the descriptor from")
    return model.backbone


def run(cfg: DictConfig, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """Evaluate the retrieval baseline of ``cfg`` and write ``<cfg.run_dir>/results.json``."""
    oracle = bool(cfg.retrieval.oracle)
    run_dir = Path(cfg.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt = cfg.get("ckpt_path")
    results: dict[str, Any] = {"status": "failed", "error": None, "overrides": list(overrides),
                               "mode": "oracle_retrieval" if oracle else "retrieval", "val": {},
                               "test": None, "test_per_sequence": {},
                               "best_ckpt": None if oracle else ckpt, "last_ckpt": None,
                               "run_dir": str(run_dir), "host": host()}
    try:
        check_extra_tests(cfg)
        torch.manual_seed(cfg.seed)
        if ckpt and not oracle and _checkpoint_file(ckpt).is_file():
            saved, _ = checkpoint_config(_checkpoint_file(ckpt), required=False)
            if saved is not None:
                cfg = with_checkpoint_config(cfg, overrides, saved)
        datamodule = instantiate_node(cfg.data)
        backbone = None
        if not oracle:
            backbone = (_checkpoint_backbone(cfg, ckpt) if ckpt
                        else ResNetBackbone(cfg.model.backbone, cfg.model.weights))
            backbone.to(cfg.retrieval.device)
        databases: dict = {}
        results.update(evaluate(datamodule, backbone, cfg.retrieval.batch_size, databases))
        results["constant"] = scene_mean_pose_errors(
            datamodule.root, datamodule.scene, list(datamodule.train_sequences),
            list(datamodule.test_sequences), "median")
        if cfg.get("extra_tests"):
            results["extra_tests"] = {
                str(name): evaluate(instantiate_node(OmegaConf.merge(cfg.data, changes)),
                                    backbone, cfg.retrieval.batch_size, databases)
                for name, changes in cfg.extra_tests.items()}
        results["status"] = "ok"
    except Exception as exc:
        results["error"] = f"{type(exc).__name__}: {exc}"
        results["traceback"] = traceback.format_exc()
        raise
    finally:
        atomic_write(run_dir / "results.json", json.dumps(results, indent=2) + "\n")
    return results
