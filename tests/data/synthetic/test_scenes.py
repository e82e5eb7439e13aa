"""The synthetic scenes on disk: the written poses are the rendered poses, caching and resuming,
the scene definitions (splits, condition ranges, clearances) and loading through the
DataModule with the Hydra data configs."""

from __future__ import annotations

import datetime as dt
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from filelock import FileLock
from hydra.utils import instantiate
from omegaconf import OmegaConf
from PIL import Image

from robustloc.data.layout import read_sequence, sequence_defect
from robustloc.data.poses import read_pose_file
from robustloc.data.prepare.synthetic import prepare_synthetic_cli
from robustloc.data.synthetic import SPLITS, generate_scene, plan_scene
from robustloc.data.synthetic.camera import PinholeCamera
from robustloc.data.synthetic.drives import CAMERA_HEIGHT, rotation_zyx
from robustloc.data.synthetic.renderer import Renderer
from robustloc.data.synthetic.traffic import points_to_own_box
from tests.helpers import stderr_lines

REPO = Path(__file__).resolve().parents[3]


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def trajectory_file(tmp_path_factory) -> Path:
    """A 24-frame drive along a gentle curve with small pitch and roll, in the _tR format,
    at UTM-like coordinates (to exercise the local origin)."""
    n = 24
    s = np.linspace(0.0, 60.0, n)
    x, y = 5735000.0 + s, 620000.0 + 0.002 * s**2
    yaw = np.arctan2(0.004 * s, 1.0)
    rot = rotation_zyx(yaw, np.radians(1.5 * np.sin(s / 7)), np.radians(np.cos(s / 5)))
    rows = np.concatenate([rot, np.stack([x, y, 110.0 + 0.01 * s], 1)[:, :, None]], 2)
    path = tmp_path_factory.mktemp("traj") / "2014-06-24-10-00-00_tR.txt"
    np.savetxt(path, rows.reshape(n, 12), fmt="%.10f")
    return path


def _generate(root: Path, trajectory: Path, **kw) -> Path:
    return generate_scene(root, "custom", kw.pop("image_size", 32), trajectories=[trajectory],
                          workers=0, progress=False, **kw)  # fmt: skip


def test_written_poses_are_the_rendered_poses(tmp_path, trajectory_file):
    scene_dir = _generate(tmp_path, trajectory_file)
    seq = read_sequence(scene_dir / "2014-06-24-10-00-00")
    # poses.txt holds the trajectory's poses, in order, at full precision.
    np.testing.assert_array_equal(seq.poses, read_pose_file(trajectory_file))
    assert seq.meta["source"] == "synthetic"
    cam = PinholeCamera.robotcar_like(32)
    assert seq.meta["image_size"] == [cam.height, cam.width]
    assert seq.meta["camera"] == pytest.approx(cam.intrinsics())
    # Rendering the written poses again reproduces every stored image exactly.
    plan = plan_scene("custom", trajectories=[trajectory_file])
    sp = plan.sequence(seq.name)
    renderer = Renderer(plan.town, cam, device="cpu")
    again = renderer.render(seq.poses, sp.condition, sp.traffic, sp.drive.times,
                            seq.poses[:, 2, 3] - CAMERA_HEIGHT).numpy()  # fmt: skip
    for path, img in zip(seq.image_paths, again, strict=True):
        np.testing.assert_array_equal(np.asarray(Image.open(path)), img)
    # One image per pose, in time order, named by the timestamps.
    assert np.all(np.diff(seq.timestamps) > 0)
    start = dt.datetime(2014, 6, 24, 9, tzinfo=dt.timezone.utc)  # 10:00 BST
    assert seq.timestamps[0] == int(start.timestamp() * 1e6)


def test_cached_resumed_and_guarded(tmp_path, trajectory_file):
    seq_dir = _generate(tmp_path, trajectory_file) / "2014-06-24-10-00-00"
    images = sorted((seq_dir / "images").glob("*.png"))
    before = {p: p.stat().st_mtime_ns for p in images}
    content = {p: p.read_bytes() for p in images}
    _generate(tmp_path, trajectory_file)  # finished: nothing is rendered again
    assert {p: p.stat().st_mtime_ns for p in images} == before
    # An interrupted run (no meta.json, some images missing) resumes with only those.
    (seq_dir / "meta.json").unlink()
    for p in images[3:6]:
        p.unlink()
    _generate(tmp_path, trajectory_file)
    assert read_sequence(seq_dir).meta["source"] == "synthetic"
    for p in images:
        assert p.read_bytes() == content[p]
        if p not in images[3:6]:
            assert p.stat().st_mtime_ns == before[p]
    # Other settings do not silently mix with a finished sequence.
    with pytest.raises(ValueError, match="overwrite"):
        _generate(tmp_path, trajectory_file, image_size=40)
    _generate(tmp_path, trajectory_file, image_size=40, overwrite=True)
    assert read_sequence(seq_dir).meta["image_size"][0] == 40


def test_loop_scenes(tmp_path):
    loop, hard = plan_scene("synth_loop"), plan_scene("synth_loop_hard")
    assert [s.name for s in loop.sequences] == ["train_a", "train_b", "test_a", "test_b"]
    assert [s.name for s in hard.sequences] == ["train_a", "train_b", "test_relit", "test_fog"]
    # One town; the training days are the same traversals in both scenes.
    np.testing.assert_array_equal(loop.town.building_corners, hard.town.building_corners)
    np.testing.assert_array_equal(loop.sequence("train_a").drive.poses,
                                  hard.sequence("train_a").drive.poses)  # fmt: skip
    assert loop.town.road.length == pytest.approx(1000.0, rel=0.01)
    for seq in loop.sequences:
        step = np.linalg.norm(np.diff(seq.drive.poses[:, :3, 3], axis=0), axis=1)
        assert 0.25 < np.median(step) < 0.35
    # Each traversal has its own lateral offsets and its own parked cars.
    a, b = loop.sequence("train_a"), loop.sequence("test_a")
    assert not np.array_equal(a.traffic.parked_corners, b.traffic.parked_corners)

    def az(plan, name):
        return plan.sequence(name).condition.sun_azimuth_deg

    lo, hi = sorted((az(loop, "train_a"), az(loop, "train_b")))
    fogs = [loop.sequence(n).condition.fog_distance for n in ("train_a", "train_b")]
    for name in ("test_a", "test_b"):
        assert lo < az(loop, name) < hi
        assert min(fogs) <= loop.sequence(name).condition.fog_distance <= max(fogs)
    assert not lo < az(hard, "test_relit") < hi
    assert hard.sequence("test_fog").condition.fog_distance <= min(fogs) / 4
    # Parked cars keep clear of every traversal of the town.
    paths = np.concatenate([s.drive.poses[:, :2, 3] for s in loop.sequences + hard.sequences])
    for seq in loop.sequences:
        for box in seq.traffic.parked_corners:
            d = points_to_own_box(np.repeat(box[None], len(paths), 0), paths)
            assert d.min() >= 1.4 - 1e-6


def test_synth_robotcar_follows_the_real_trajectories(robotcar_poses_dir):
    plan = plan_scene("synth_robotcar", trajectory_dir=robotcar_poses_dir)
    for seq in plan.sequences:
        poses = read_pose_file(robotcar_poses_dir / f"{seq.name}_tR.txt")
        np.testing.assert_array_equal(seq.drive.poses, poses)
    # Morning sun in the east for the training days, afternoon sun in the south-west for test.
    assert 70 < plan.sequence("2014-06-26-08-53-56").condition.sun_azimuth_deg < 120
    assert 215 < plan.sequence("2014-06-23-15-36-04").condition.sun_azimuth_deg < 265
    # No building within 6.5 m of any of the four trajectories (checked along the edges).
    paths = np.concatenate([s.drive.poses[::2, :2, 3] for s in plan.sequences])
    paths = paths - plan.town.origin[:2]
    t = np.linspace(0, 1, 30)[:, None]
    for c in plan.town.building_corners:
        edges = np.concatenate([c[k] + t * (c[(k + 1) % 4] - c[k]) for k in range(4)])
        near = np.abs(paths - edges.mean(0)).max(1) < 60
        if near.any():
            assert np.linalg.norm(edges[:, None] - paths[None, near], axis=2).min() >= 6.4


def test_synth_robotcar_without_trajectories_is_a_procedural_route(monkeypatch):
    monkeypatch.delenv("ROBUSTLOC_ROBOTCAR_POSES", raising=False)
    plan = plan_scene("synth_robotcar")
    again = plan_scene("synth_robotcar")
    train, test = SPLITS["synth_robotcar"]
    assert [s.name for s in plan.sequences] == train + test
    assert plan.source["road"] == "procedural RobotCar-like loop"
    for seq, same in zip(plan.sequences, again.sequences, strict=True):
        np.testing.assert_array_equal(seq.drive.poses, same.drive.poses)
        # At Oxford's UTM coordinates, driven round the ~1 km loop.
        xy = seq.drive.poses[:, :2, 3]
        assert np.abs(xy.mean(0) - [5735900.0, 620150.0]).max() < 300
        assert np.linalg.norm(np.diff(xy, axis=0), axis=1).sum() > 800
    # The sun still follows each recording's date and time.
    assert 70 < plan.sequence("2014-06-26-08-53-56").condition.sun_azimuth_deg < 120
    assert 215 < plan.sequence("2014-06-23-15-36-04").condition.sun_azimuth_deg < 265


def test_synth_robotcar_with_a_missing_trajectory_folder_says_so(tmp_path):
    with pytest.raises(FileNotFoundError, match="RobotCar trajectory folder not found"):
        plan_scene("synth_robotcar", trajectory_dir=tmp_path / "nowhere")


def test_scene_loads_through_the_datamodule(tmp_path):
    generate_scene(tmp_path, "synth_loop", 32, max_frames=24, workers=0, progress=False)
    data = OmegaConf.load(REPO / "src/robustloc/conf/data/synth_loop.yaml")
    cfg = OmegaConf.create({"data_root": str(tmp_path), "data": data})
    dm = instantiate(cfg.data, n_frames=3, skip=2, image_size=32, batch_size=4, num_workers=0,
                     augmentation="none", persistent_workers=False)  # fmt: skip
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["images"].shape[:3] == (4, 3, 3)
    assert batch["images"].shape[-1] == 32
    dm.setup("test")
    assert dm.test_dataset.sequence_names == ["test_a", "test_b"]
    frames = [b["frames"][:, 1] for b in dm.test_dataloader()]
    assert torch.cat(frames).numel() == 48
    seq = read_sequence(tmp_path / "synth_loop" / "test_a")
    first = next(iter(dm.test_dataloader()))
    centre = first["frames"][0, 1].item()
    np.testing.assert_allclose(first["poses"][0, 1].numpy(), seq.poses[centre])
    # synth_loop_hard shares the training days: their files are linked, not rendered again.
    generate_scene(tmp_path, "synth_loop_hard", 32, max_frames=24, sequences=["train_a"],
                   workers=0, progress=False)  # fmt: skip
    a = read_sequence(tmp_path / "synth_loop" / "train_a")
    b = read_sequence(tmp_path / "synth_loop_hard" / "train_a")
    np.testing.assert_array_equal(a.poses, b.poses)
    assert all(p.samefile(q) for p, q in zip(a.image_paths, b.image_paths, strict=True))


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert prepare_synthetic_cli(["--root", str(tmp_path), "--scene", "nowhere"]) == 2
    err = capsys.readouterr().err.strip()
    assert "nowhere" in err and "synth_loop" in err and len(err.splitlines()) == 1
    missing = tmp_path / "missing_tR.txt"
    assert prepare_synthetic_cli(["--scene", "x", "--trajectory", str(missing)]) == 2
    assert str(missing) in capsys.readouterr().err


def test_a_rerun_repairs_a_damaged_finished_sequence(tmp_path, trajectory_file):
    seq_dir = _generate(tmp_path, trajectory_file) / "2014-06-24-10-00-00"
    images = sorted((seq_dir / "images").glob("*.png"))
    content = {p: p.read_bytes() for p in images}
    # What two writers with other settings leave: meta.json there, images missing or resized.
    for p in images[:3]:
        p.unlink()
    Image.new("RGB", (40, 40)).save(images[5])
    assert sequence_defect(seq_dir) is not None
    _generate(tmp_path, trajectory_file)
    assert sequence_defect(seq_dir) is None
    assert sorted((seq_dir / "images").glob("*.png")) == images
    for p in images:
        assert p.read_bytes() == content[p]


def _prepare_command(root: Path, trajectory: Path, size: int) -> list[str]:
    return [sys.executable, "-m", "robustloc.data.prepare", "synthetic", "--root", str(root),
            "--scene", "custom", "--trajectory", str(trajectory), "--image-size", str(size),
            "--workers", "0", "--no-progress"]


def test_a_concurrent_writer_is_refused_with_one_line(tmp_path, trajectory_file, capfd, caplog):
    from robustloc.data.prepare.command import main

    scene_dir = tmp_path / "custom"
    scene_dir.mkdir()
    with FileLock(scene_dir / ".prepare.lock", timeout=0):
        assert main(_prepare_command(tmp_path, trajectory_file, 32)[3:]) == 2
    assert stderr_lines(capfd, caplog, logging.INFO) == [
        f"robustloc-prepare synthetic: error: {scene_dir}: another robustloc-prepare is "
        f"writing this scene (it holds {scene_dir / '.prepare.lock'}); wait for it to finish"]
    assert not (scene_dir / "2014-06-24-10-00-00").exists()


@pytest.mark.slow
def test_two_writers_at_once_leave_one_whole_scene(tmp_path, trajectory_file):
    """Two runs with other settings at once, as two processes: one writes the scene, the other
    is refused (by the lock, or by the finished sequence of other settings)."""
    scene_dir = tmp_path / "custom"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen(_prepare_command(tmp_path, trajectory_file, size), env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for size in (32, 40)]
    results = [(p.wait(timeout=300), p.communicate()[1]) for p in procs]
    assert sorted(code for code, _ in results) == [0, 2], results
    [err] = [err for code, err in results if code == 2]
    assert len(err.strip().splitlines()) == 1, err
    assert sequence_defect(scene_dir / "2014-06-24-10-00-00") is None
