"""Retrieval baselines: the oracle never loses to retrieval, a query in the database is found
exactly, the oracle equals a k-d tree's nearest neighbour, and robustloc-retrieval writes
results.json like a test run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from scipy.spatial import cKDTree

from robustloc.models.backbone import ResNetBackbone
from robustloc.models.baselines import PoseNet
from robustloc.training.configs import CONFIG_DIR
from robustloc.training.retrieval_baselines import (
    descriptors,
    evaluate,
    frame_dataset,
    nearest_descriptor_poses,
    oracle_poses,
    split_poses,
)
from robustloc.training.run import instantiate_node
from robustloc.training.summary import format_run_summary
from tests.helpers import run_hydra_app

pytestmark = pytest.mark.usefixtures("one_thread")

DATA = ["data.image_size=32", "data.num_workers=0", "data.persistent_workers=false",
        "model.backbone=resnet18"]



@pytest.fixture()
def datamodule(tiny_root):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("retrieval", overrides=[f"data_root={tiny_root}", *DATA])
    dm = instantiate_node(cfg.data)
    dm.setup()
    return dm


def _translation_errors(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    return np.linalg.norm(pred[:, :3, 3] - true[:, :3, 3], axis=-1)


def test_oracle_is_never_worse_than_retrieval_frame_by_frame(datamodule):
    torch.manual_seed(0)
    backbone = ResNetBackbone("resnet18")
    db = frame_dataset(datamodule, datamodule.train_dataset)
    db_poses, _ = split_poses(datamodule.train_dataset)
    test = frame_dataset(datamodule, datamodule.test_dataset)
    true, _ = split_poses(datamodule.test_dataset)
    retrieved = nearest_descriptor_poses(descriptors(backbone, db), db_poses,
                                         descriptors(backbone, test))
    oracle = oracle_poses(db_poses, true)
    assert np.all(_translation_errors(oracle, true) <= _translation_errors(retrieved, true))
    results = {"retrieval": evaluate(datamodule, backbone), "oracle": evaluate(datamodule, None)}
    for split in ("val", "test"):
        for key in ("t_mean", "t_median"):
            assert results["oracle"][split][key] <= results["retrieval"][split][key]
    np.testing.assert_allclose(results["oracle"]["test"]["t_mean"],
                               _translation_errors(oracle, true).mean(), rtol=1e-12)


def test_oracle_is_the_nearest_training_position(datamodule):
    db_poses, _ = split_poses(datamodule.train_dataset)
    true, _ = split_poses(datamodule.test_dataset)
    _, index = cKDTree(db_poses[:, :3, 3]).query(true[:, :3, 3])
    np.testing.assert_array_equal(oracle_poses(db_poses, true), db_poses[index])


def test_a_query_whose_frame_is_in_the_database_has_zero_error(datamodule):
    torch.manual_seed(0)
    backbone = ResNetBackbone("resnet18")
    train, test = datamodule.train_dataset, datamodule.test_dataset
    db_desc = torch.cat([descriptors(backbone, frame_dataset(datamodule, train)),
                         descriptors(backbone, frame_dataset(datamodule, test))])
    db_poses = np.concatenate([split_poses(train)[0], split_poses(test)[0]])
    true, _ = split_poses(test)
    found = nearest_descriptor_poses(db_desc, db_poses,
                                     descriptors(backbone, frame_dataset(datamodule, test)))
    np.testing.assert_array_equal(found, true)


def _run_here(tiny_root: Path, run_dir: Path, *extra: str) -> dict:
    """``robustloc-retrieval``'s job in-process; its ``results.json``."""
    from robustloc.training.retrieval_baselines import run

    given = [f"data_root={tiny_root}", *DATA, *extra]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("retrieval", overrides=[*given, f"run_dir={run_dir}"])
    run(cfg, overrides=given)
    return json.loads((run_dir / "results.json").read_text())


def test_console_writes_results_like_a_test_run_from_a_checkpoint(datamodule, tiny_root,
                                                                  tmp_path, capsys):
    torch.manual_seed(1)
    model = PoseNet(backbone="resnet18", hidden=16)
    ckpt = tmp_path / "posenet.ckpt"
    torch.save({"state_dict": {f"model.{k}": v for k, v in model.state_dict().items()}}, ckpt)
    res = _run_here(tiny_root, tmp_path / "ret", "model=posenet", "++model.hidden=16",
                    f"ckpt_path={ckpt}")
    assert res["status"] == "ok" and res["mode"] == "retrieval" and res["best_ckpt"] == str(ckpt)
    assert set(res["test"]) >= {"t_mean", "t_median", "r_mean", "r_median"}
    assert set(res["test_per_sequence"]) == {"test_a", "test_b"}
    # The descriptor is the checkpoint's trunk: the same numbers as evaluating it here.
    expected = evaluate(datamodule, model.backbone)
    assert res["test"] == pytest.approx(expected["test"], rel=1e-9)
    # It says what it is doing, and its summary ends with the errors and where they went.
    train_frames = len(datamodule.train_dataset)
    assert (f"robustloc-retrieval: describing the {train_frames} training frames (the database)"
            in capsys.readouterr().out)
    summary = format_run_summary(res, res["mode"])
    assert f"Test errors on all {len(datamodule.test_dataset)} test frames:" in summary
    assert f"results:         {tmp_path / 'ret' / 'results.json'}" in summary
    oracle = _run_here(tiny_root, tmp_path / "oracle", "retrieval.oracle=true")
    assert oracle["mode"] == "oracle_retrieval"
    assert oracle["test"]["t_mean"] <= res["test"]["t_mean"]


def test_missing_checkpoint_fails_and_is_recorded(tiny_root, tmp_path, capfd):
    from robustloc.training.retrieval import main

    status = run_hydra_app(main, f"data_root={tiny_root}", *DATA,
                           f"run_dir={tmp_path / 'bad'}", f"ckpt_path={tmp_path / 'none.ckpt'}",
                           cwd=tmp_path, name="robustloc-retrieval")
    err = capfd.readouterr().err
    assert status != 0
    assert "ckpt_path:" in err and "does not exist" in err
    res = json.loads((tmp_path / "bad" / "results.json").read_text())
    assert res["status"] == "failed" and "does not exist" in res["error"]


def test_a_run_folder_stands_for_its_best_checkpoint_and_extra_tests_are_scored(
        datamodule, tiny_root, tmp_path):
    torch.manual_seed(2)
    model = PoseNet(backbone="resnet18", hidden=16)
    run_dir = tmp_path / "train"
    (run_dir / "checkpoints").mkdir(parents=True)
    ckpt = run_dir / "checkpoints" / "best-epoch000-step0000002.ckpt"
    torch.save({"state_dict": {f"model.{k}": v for k, v in model.state_dict().items()}}, ckpt)
    (run_dir / "results.json").write_text(json.dumps({"status": "ok", "best_ckpt": str(ckpt)}))
    res = _run_here(tiny_root, tmp_path / "ret", "model=posenet", "++model.hidden=16",
                    f"ckpt_path={run_dir}", "extra_tests={again: {scene: synth_loop}}")
    expected = evaluate(datamodule, model.backbone)
    assert res["test"] == pytest.approx(expected["test"], rel=1e-9)
    # The same test traversals again: the same errors.
    assert res["extra_tests"]["again"]["test"] == pytest.approx(res["test"], rel=1e-9)


def test_test_sets_sharing_the_training_frames_describe_them_once(datamodule, tiny_root,
                                                                   monkeypatch):
    import robustloc.training.retrieval_baselines as retrieval

    torch.manual_seed(0)
    backbone = ResNetBackbone("resnet18")
    described = []

    def counting(backbone, dataset, *args):
        described.append(len(dataset))
        return descriptors(backbone, dataset, *args)

    monkeypatch.setattr(retrieval, "descriptors", counting)
    databases: dict = {}
    first = evaluate(datamodule, backbone, databases=databases)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("retrieval", overrides=[f"data_root={tiny_root}", *DATA])
    again = evaluate(instantiate_node(cfg.data), backbone, databases=databases)
    sizes = [len(getattr(datamodule, f"{split}_dataset")) for split in ("train", "val", "test")]
    assert described == [*sizes, *sizes[1:]]  # the database once, validation and test twice
    assert again["test"] == pytest.approx(first["test"], rel=1e-12)
    retrieval_only = evaluate(datamodule, backbone)
    assert retrieval_only["test"] == pytest.approx(first["test"], rel=1e-12)


def test_a_checkpoint_alone_gives_its_trunk_and_window(tiny_root, tiny_run, tmp_path):
    from robustloc.inference.checkpoint import load_checkpoint
    from robustloc.training.retrieval_baselines import run

    best = Path(json.loads((tiny_run / "results.json").read_text())["best_ckpt"])
    ckpt = tmp_path / "alone" / "model.ckpt"
    ckpt.parent.mkdir()
    ckpt.write_bytes(best.read_bytes())
    # No model or window overrides: both come from the checkpoint (resnet18, 3 frames, skip 1,
    # 32 px; the composed defaults are resnet34, 5, 10, 128 px).
    given = [f"ckpt_path={ckpt}", "data.num_workers=0", "data.persistent_workers=false",
             f"data_root={tiny_root}"]
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        cfg = compose("retrieval", overrides=[*given, f"run_dir={tmp_path / 'ret'}"])
    assert cfg.model.backbone == "resnet34" and cfg.data.image_size == 128
    res = run(cfg, overrides=given)
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        trained = compose("retrieval",
                          overrides=[*given, *DATA, "data.n_frames=3", "data.skip=1"])
    same = instantiate_node(trained.data)
    same.setup()
    expected = evaluate(same, load_checkpoint(ckpt).model.backbone)
    assert res["status"] == "ok" and res["test"] == pytest.approx(expected["test"], rel=1e-9)
