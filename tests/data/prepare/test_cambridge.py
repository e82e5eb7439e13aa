"""Cambridge Landmarks scene folders -> prepared layout: the pose convention (forward axis along
the walk), a round trip of the line format, known poses, splits, errors, the command."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from robustloc.data.layout import read_sequence
from robustloc.data.poses import PoseStats
from robustloc.data.prepare.cambridge import (
    format_line,
    line_to_pose,
    prepare_cambridge,
    read_dataset_file,
)
from tests.helpers import stderr_lines

HEADER = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"
# seq1 in the training file, seq2 in the test file; frame numbers with gaps, listed out of order.
FRAMES = {"seq1": [3, 1, 2, 7, 5], "seq2": [2, 1, 4]}


def walking_pose(seq: int, frame: int) -> np.ndarray:
    """Camera-to-world pose of a camera walking along a curve on the ground (world z up),
    looking where it goes (camera z forward, y down, x right)."""
    s = 0.5 * frame + 3.0 * seq
    centre = np.array([10.0 * np.sin(0.2 * s), 8.0 * s, 1.7 + 0.01 * s])
    tangent = np.array([2.0 * np.cos(0.2 * s), 8.0, 0.01])
    forward = tangent / np.linalg.norm(tangent)
    down = np.array([0.0, 0.0, -1.0])
    down -= forward * (down @ forward)
    down /= np.linalg.norm(down)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([np.cross(down, forward), down, forward], axis=1)
    pose[:3, 3] = centre
    return pose


def cambridge_line(name: str, pose: np.ndarray) -> str:
    """The dataset's convention, written with scipy: the camera centre and the world-to-camera
    rotation as W P Q R."""
    x, y, z, w = Rotation.from_matrix(pose[:3, :3].T).as_quat()
    return f"{name} " + " ".join(f"{v:.17g}" for v in [*pose[:3, 3], w, x, y, z])


def write_scene(raw: Path, scene: str = "KingsCollege") -> Path:
    scene_dir = raw / scene
    files = {"seq1": "dataset_train.txt", "seq2": "dataset_test.txt"}
    for seq, frames in FRAMES.items():
        (scene_dir / seq).mkdir(parents=True)
        lines = []
        for frame in frames:
            rgb = np.full((27, 48, 3), 30 * frame, dtype=np.uint8)
            Image.fromarray(rgb).save(scene_dir / seq / f"frame{frame:05d}.png")
            lines.append(cambridge_line(f"{seq}/frame{frame:05d}.png",
                                        walking_pose(int(seq[-1]), frame)))
        (scene_dir / files[seq]).write_text(HEADER + "\n".join(lines) + "\n")
    return scene_dir


@pytest.fixture()
def raw_root(tmp_path) -> Path:
    write_scene(tmp_path / "raw")
    return tmp_path / "raw"


def test_camera_looks_along_the_direction_of_travel(raw_root, tmp_path):
    prepare_cambridge(raw_root, tmp_path / "out", image_size=9, progress=False)
    seq = read_sequence(tmp_path / "out" / "cambridge_KingsCollege" / "seq1")
    travel = np.diff(seq.poses[:, :3, 3], axis=0)
    travel /= np.linalg.norm(travel, axis=1, keepdims=True)
    forward = seq.poses[:-1, :3, 2]
    assert (np.sum(forward * travel, axis=1) > 0.99).all()
    assert (seq.poses[:, 2, 1] < -0.99).all()  # image down is world down
    # The other reading (the quaternion as camera-to-world) fails the same invariant.
    text = (raw_root / "KingsCollege" / "dataset_train.txt").read_text().splitlines()[3:]
    wrong = []
    for line in sorted(text, key=lambda t: int(t.split()[0][-9:-4])):
        values = np.array(line.split()[1:], dtype=float)
        w, x, y, z = values[3:]
        wrong.append(Rotation.from_quat([x, y, z, w]).as_matrix()[:, 2])
    assert not (np.sum(np.array(wrong)[:-1] * travel, axis=1) > 0.99).all()


def test_prepared_poses_and_splits_are_the_known_ones(raw_root, tmp_path):
    out = tmp_path / "out"
    prepared = prepare_cambridge(raw_root, out, image_size=9, progress=False)
    assert [p.name for p in prepared] == ["seq1", "seq2"]
    for seq_name, split in (("seq1", "train"), ("seq2", "test")):
        seq = read_sequence(out / "cambridge_KingsCollege" / seq_name)
        frames = sorted(FRAMES[seq_name])
        assert seq.timestamps.tolist() == frames
        want = np.stack([walking_pose(int(seq_name[-1]), f) for f in frames])
        np.testing.assert_allclose(seq.poses, want, rtol=0, atol=1e-9)
        assert seq.meta["split"] == split and seq.meta["image_size"] == [9, 16]
        assert int(np.asarray(Image.open(seq.image_paths[-1]))[4, 8, 0]) == 30 * frames[-1]


def test_round_trip_through_the_line_format(tmp_path):
    rng = np.random.default_rng(0)
    poses = np.tile(np.eye(4), (20, 1, 1))
    poses[:, :3, :3] = Rotation.random(20, random_state=1).as_matrix()
    poses[:, :3, 3] = rng.normal(scale=50.0, size=(20, 3))
    lines = [format_line(f"seq3/frame{k + 1:05d}.png", p) for k, p in enumerate(poses)]
    path = tmp_path / "dataset_test.txt"
    path.write_text(HEADER + "\n".join(lines) + "\n")
    entries = read_dataset_file(path)
    assert [(e.sequence, e.frame) for e in entries] == [("seq3", k + 1) for k in range(20)]
    np.testing.assert_allclose(np.stack([e.pose for e in entries]), poses, rtol=0, atol=1e-12)
    assert all(float(line.split()[4]) >= 0 for line in lines)  # W >= 0
    # A line the dataset writes (ShopFacade seq1/frame00001.png): the pose's rotation is the
    # transpose of the quaternion's, and its translation the camera centre.
    values = np.array([-0.157816, -10.413150, 1.832074, 0.712261, 0.682691, -0.123193, 0.106962])
    pose = line_to_pose(values)
    q = values[3:] / np.linalg.norm(values[3:])
    r_wc = Rotation.from_quat([*q[1:], q[0]]).as_matrix()
    np.testing.assert_allclose(pose[:3, :3], r_wc.T, atol=1e-12)
    np.testing.assert_array_equal(pose[:3, 3], values[:3])


def _fails(raw_root, tmp_path, match, scenes=None):
    with pytest.raises((ValueError, FileNotFoundError), match=match) as info:
        prepare_cambridge(raw_root, tmp_path / "out", scenes, image_size=9, progress=False)
    assert "\n" not in str(info.value)
    assert not list((tmp_path / "out").rglob("meta.json"))


def test_malformed_line_names_file_and_line(raw_root, tmp_path):
    path = raw_root / "KingsCollege" / "dataset_test.txt"
    lines = path.read_text().splitlines()
    lines[4] = " ".join(lines[4].split()[:-1])  # six numbers
    path.write_text("\n".join(lines) + "\n")
    _fails(raw_root, tmp_path,
           r"dataset_test\.txt:5: expected 'seqN/frameXXXXX\.png X Y Z W P Q R'")


def test_missing_image_names_the_line(raw_root, tmp_path):
    (raw_root / "KingsCollege" / "seq1" / "frame00007.png").unlink()
    _fails(raw_root, tmp_path, r"dataset_train\.txt:7: image .*seq1/frame00007\.png not found")


def test_unknown_scene_is_named(raw_root, tmp_path):
    _fails(raw_root, tmp_path, r"raw/Kings: not a Cambridge Landmarks scene folder", ["Kings"])


def test_a_sequence_in_both_splits_is_refused(raw_root, tmp_path):
    path = raw_root / "KingsCollege" / "dataset_test.txt"
    extra = cambridge_line("seq1/frame00009.png", walking_pose(1, 9))
    path.write_text(path.read_text() + extra + "\n")
    _fails(raw_root, tmp_path, r"dataset_test\.txt:7: seq1 is also in dataset_train\.txt")


def test_command_line_raw_and_root(raw_root, tmp_path, capfd, caplog):
    from robustloc.data.prepare.command import main

    out = tmp_path / "prepared"
    args = ["cambridge", "--raw", str(raw_root), "--root", str(out), "--image-size", "9",
            "--workers", "2", "--no-progress"]
    assert main(args) == 0
    meta = json.loads((out / "cambridge_KingsCollege" / "seq2" / "meta.json").read_text())
    assert meta["source"] == "cambridge" and meta["split"] == "test"
    capfd.readouterr()
    caplog.clear()
    assert main([*args[:5], "--scenes", "Nowhere"]) == 2
    # robustloc-prepare logs INFO to stderr (logging.basicConfig): one line in all.
    [err] = stderr_lines(capfd, caplog, logging.INFO)
    assert "Nowhere" in err


# Five lines of the dataset itself (ShopFacade/dataset_test.txt, seq1 frames 1, 10, 20, 30, 36):
# a handheld walk past the shop front while the heading turns by about 75 degrees.
SHOP_FACADE = [
    [-0.157816, -10.41315, 1.832074, 0.712261, 0.682691, -0.123193, 0.106962],
    [-3.590961, -8.820725, 1.868076, 0.7041, 0.65299, -0.177909, 0.214934],
    [-9.548701, -4.138035, 1.984069, 0.623732, 0.544593, -0.376832, 0.415179],
    [-12.380997, 2.330192, 2.050663, 0.501165, 0.467195, -0.495135, 0.534232],
    [-11.108467, 5.492242, 1.83195, 0.549615, 0.543951, -0.453159, 0.443495],
]


def test_real_lines_keep_the_camera_upright_while_it_turns():
    """A handheld camera turns about the vertical and hardly rolls: read as camera centre plus
    world-to-camera rotation, the real lines keep the image's down axis on one world direction
    while the viewing direction sweeps; read the other way, the down axis would swing instead."""
    poses = np.stack([line_to_pose(np.array(v)) for v in SHOP_FACADE])
    down, forward = poses[:, :3, 1], poses[:, :3, 2]
    assert np.degrees(np.arccos(np.clip(down @ down[0], -1, 1))).max() < 10.0
    assert np.degrees(np.arccos(np.clip(forward @ forward[0], -1, 1))).max() > 60.0
    wrong_down = np.stack([Rotation.from_quat([*v[4:], v[3]]).as_matrix()[:, 1]
                           for v in SHOP_FACADE])
    assert np.degrees(np.arccos(np.clip(wrong_down @ wrong_down[0], -1, 1))).max() > 60.0


# GreatCourt's dataset_train.txt line 1470 as distributed (alexgkendall/caffe-posenet issue #24).
BROKEN = ("seq5/frame00297.png 3117382476.410000 -137672612.290000 -1240777531.790000 "
          "0.308042 -0.508641 0.232939 0.769503")


def test_a_broken_line_is_dropped_named_and_recorded(tmp_path, caplog):
    scene_dir = tmp_path / "raw" / "GreatCourt"
    lines = {"dataset_train.txt": [], "dataset_test.txt": []}
    for seq, split in ((5, "dataset_train.txt"), (2, "dataset_test.txt")):
        (scene_dir / f"seq{seq}").mkdir(parents=True)
        for frame in range(294, 301):
            Image.fromarray(np.full((27, 48, 3), frame - 250, np.uint8)).save(
                scene_dir / f"seq{seq}" / f"frame{frame:05d}.png")
            name = f"seq{seq}/frame{frame:05d}.png"
            lines[split].append(BROKEN if name == BROKEN.split()[0]
                                else cambridge_line(name, walking_pose(seq, frame)))
    for split, rows in lines.items():
        (scene_dir / split).write_text(HEADER + "\n".join(rows) + "\n")
    prepare_cambridge(tmp_path / "raw", tmp_path / "out", image_size=9, progress=False)
    seq = read_sequence(tmp_path / "out" / "cambridge_GreatCourt" / "seq5")
    assert seq.timestamps.tolist() == [294, 295, 296, 298, 299, 300]
    [dropped] = seq.meta["dropped_poses"]
    assert dropped["image"] == "seq5/frame00297.png" and dropped["line"] == "dataset_train.txt:7"
    assert dropped["translation"][0] == pytest.approx(3117382476.41)
    [message] = [r.getMessage() for r in caplog.records if "frame00297" in r.getMessage()]
    assert "dataset_train.txt:7: seq5/frame00297.png dropped" in message
    assert read_sequence(tmp_path / "out" / "cambridge_GreatCourt" / "seq2").meta[
        "dropped_poses"] == []
    stats = PoseStats.from_poses([seq.poses])
    assert (np.asarray(stats.std) < 100.0).all()
    want = np.stack([walking_pose(5, f) for f in seq.timestamps])
    np.testing.assert_allclose(seq.poses, want, atol=1e-9, rtol=0)
