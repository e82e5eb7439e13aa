"""7-Scenes scene folders -> prepared layout: known poses, the split files, errors, the command."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from robustloc.data.layout import read_sequence
from robustloc.data.prepare.sevenscenes import prepare_sevenscenes
from tests.helpers import stderr_lines

FRAMES = 4
SPLITS = {"seq-01": "train", "seq-02": "test", "seq-03": "train"}


def known_pose(seq: int, frame: int) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_rotvec([0.1 * seq, -0.2 * frame, 0.05 * seq * frame]).as_matrix()
    pose[:3, 3] = [0.03 * frame - 1.0 / 3.0, 0.01 * seq, 1.25 + 0.01 * frame]
    return pose


def write_scene(raw: Path, scene: str = "chess") -> Path:
    scene_dir = raw / scene
    for name in SPLITS:
        seq = int(name[-2:])
        folder = scene_dir / name
        folder.mkdir(parents=True)
        for frame in range(FRAMES):
            rgb = np.full((30, 40, 3), 40 * frame + seq, dtype=np.uint8)
            Image.fromarray(rgb).save(folder / f"frame-{frame:06d}.color.png")
            (folder / f"frame-{frame:06d}.depth.png").write_bytes(b"ignored")
            rows = ["\t".join(f"{v:.17g}" for v in row) for row in known_pose(seq, frame)]
            (folder / f"frame-{frame:06d}.pose.txt").write_text("\n".join(rows) + "\n")
    # As in the dataset: "sequenceN" lines, the test split not in sequence order.
    (scene_dir / "TrainSplit.txt").write_text("sequence1\nsequence3\n")
    (scene_dir / "TestSplit.txt").write_text("sequence2\n")
    return scene_dir


@pytest.fixture()
def raw_root(tmp_path) -> Path:
    write_scene(tmp_path / "raw")
    return tmp_path / "raw"


def test_prepared_poses_and_splits_are_the_known_ones(raw_root, tmp_path):
    out = tmp_path / "out"
    prepared = prepare_sevenscenes(raw_root, out, image_size=16, progress=False)
    assert [p.name for p in prepared] == sorted(SPLITS)
    for name, split in SPLITS.items():
        seq = read_sequence(out / "7scenes_chess" / name)
        assert seq.timestamps.tolist() == list(range(FRAMES))
        want = np.stack([known_pose(int(name[-2:]), f) for f in range(FRAMES)])
        np.testing.assert_allclose(seq.poses, want, rtol=0, atol=1e-9)
        assert seq.meta["split"] == split and seq.meta["image_size"] == [16, 21]
        image = np.asarray(Image.open(seq.image_paths[2]))
        assert image.shape == (16, 21, 3) and int(image[8, 10, 0]) == 80 + int(name[-2:])


def test_resumes_and_a_finished_run_is_a_no_op(raw_root, tmp_path):
    out = tmp_path / "out"
    prepare_sevenscenes(raw_root, out, image_size=16, progress=False)
    seq_dir = out / "7scenes_chess" / "seq-02"
    before = (seq_dir / "poses.txt").stat().st_mtime_ns
    prepare_sevenscenes(raw_root, out, image_size=16, progress=False)
    assert (seq_dir / "poses.txt").stat().st_mtime_ns == before
    (seq_dir / "meta.json").unlink()
    (seq_dir / "images" / "3.png").unlink()
    prepare_sevenscenes(raw_root, out, image_size=16, progress=False)
    assert len(read_sequence(seq_dir)) == FRAMES


def _fails(raw_root, tmp_path, match, scenes=None):
    with pytest.raises((ValueError, FileNotFoundError), match=match) as info:
        prepare_sevenscenes(raw_root, tmp_path / "out", scenes, image_size=16, progress=False)
    assert "\n" not in str(info.value)
    assert not list((tmp_path / "out").rglob("meta.json"))


def test_malformed_pose_line_names_file_and_line(raw_root, tmp_path):
    pose_file = raw_root / "chess" / "seq-01" / "frame-000002.pose.txt"
    lines = pose_file.read_text().splitlines()
    lines[2] = "0.1 0.2 oops 0.4"
    pose_file.write_text("\n".join(lines) + "\n")
    _fails(raw_root, tmp_path, r"seq-01/frame-000002\.pose\.txt:3: expected 4 finite numbers")


def test_malformed_split_line_names_file_and_line(raw_root, tmp_path):
    (raw_root / "chess" / "TrainSplit.txt").write_text("sequence1\nthird one\n")
    _fails(raw_root, tmp_path, r"TrainSplit\.txt:2: expected a sequence such as 'sequence1'")


def test_missing_image_is_named(raw_root, tmp_path):
    (raw_root / "chess" / "seq-01" / "frame-000001.color.png").unlink()
    _fails(raw_root, tmp_path, r"seq-01/frame-000001\.color\.png: image missing")


def test_unknown_scene_is_named(raw_root, tmp_path):
    _fails(raw_root, tmp_path, r"raw/kitchen: not a 7-Scenes scene folder .*found: chess",
           scenes=["kitchen"])


def test_zipped_sequence_asks_for_unzipping(raw_root, tmp_path):
    (raw_root / "chess" / "TestSplit.txt").write_text("sequence2\nsequence4\n")
    (raw_root / "chess" / "seq-04.zip").write_bytes(b"PK")
    with pytest.raises(FileNotFoundError, match=r"seq-04: sequence folder not found; unzip"):
        prepare_sevenscenes(raw_root, tmp_path / "out", image_size=16, progress=False)


def test_command_line_raw_and_root(raw_root, tmp_path, capfd, caplog):
    from robustloc.data.prepare.command import main

    out = tmp_path / "prepared"
    args = ["7scenes", "--raw", str(raw_root), "--root", str(out), "--image-size", "16",
            "--workers", "1", "--no-progress"]
    assert main(args) == 0
    meta = json.loads((out / "7scenes_chess" / "seq-03" / "meta.json").read_text())
    assert meta["source"] == "7scenes" and meta["split"] == "train"
    capfd.readouterr()
    caplog.clear()
    assert main([*args[:5], "--scenes", "nowhere"]) == 2
    # robustloc-prepare logs INFO to stderr (logging.basicConfig): one line in all.
    [err] = stderr_lines(capfd, caplog, logging.INFO)
    assert "nowhere" in err
