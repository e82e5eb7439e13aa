"""``robustloc-prepare check`` on the preparers' own fixtures: it passes on each, and a missing
frame, a wrong image size, a recording in another frame or a NaN pose fail with one line naming
the sequence (or scene), and a non-zero exit status."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from robustloc.data.layout import read_sequence
from robustloc.data.poses import read_prepared_poses, write_prepared_poses
from robustloc.data.prepare import counts
from robustloc.data.prepare.cambridge import prepare_cambridge
from robustloc.data.prepare.check import check_root, frame_offsets
from robustloc.data.prepare.command import main as prepare_main
from robustloc.data.prepare.fourseasons import prepare_fourseasons
from robustloc.data.prepare.reference import prepare_reference
from robustloc.data.prepare.robotcar import prepare_robotcar
from robustloc.data.prepare.sevenscenes import prepare_sevenscenes
from tests.data.prepare import test_cambridge, test_fourseasons, test_robotcar, test_sevenscenes

TRAVERSAL = "2014-01-01-00-00-00"  # no count on record unless a test puts one there


@pytest.fixture(scope="module")
def prepared(tmp_path_factory) -> Path:
    """One root with a scene of every preparer's fixture."""
    tmp = tmp_path_factory.mktemp("check")
    raw, root = tmp / "raw", tmp / "prepared"
    test_robotcar.write_traversal(raw / "robotcar" / TRAVERSAL)
    test_robotcar.write_traversal(raw / "robotcar" / "2014-01-02-00-00-00")
    prepare_robotcar(raw / "robotcar", root, "loop", image_size=32, progress=False)
    for name, seed in ((test_fourseasons.FIRST, 1), (test_fourseasons.SECOND, 2)):
        test_fourseasons.write_recording(raw / "4seasons" / name, seed=seed)
    prepare_fourseasons(raw / "4seasons", root, "4seasons_campus", image_size=32,
                        progress=False)
    test_cambridge.write_scene(raw / "cambridge", "Fixture")
    prepare_cambridge(raw / "cambridge", root, image_size=9, progress=False)
    test_sevenscenes.write_scene(raw / "7scenes", "fixture")
    prepare_sevenscenes(raw / "7scenes", root, image_size=16, progress=False)
    return root


def _failures(root: Path, image_size: int) -> list[str]:
    return [line for line in check_root(root, image_size).lines if line.startswith("FAIL")]


def test_every_fixture_passes(prepared, capsys):
    scenes = {"loop": 32, "4seasons_campus": 32, "cambridge_Fixture": 9, "7scenes_fixture": 16}
    for scene, size in scenes.items():
        root = prepared.parent / f"only_{scene}"
        if not root.exists():
            root.mkdir()
            (root / scene).symlink_to(prepared / scene)
        report = check_root(root, size)
        assert report.ok, report.lines
        seqs = [p.name for p in (prepared / scene).iterdir() if (p / "meta.json").is_file()]
        for seq in seqs:
            assert sum(line.startswith(f"ok   {scene}/{seq}:") for line in report.lines) == 1
        assert any(f"{scene}: " in line and "one frame" in line for line in report.lines)
    assert prepare_main(["check", "--root", str(prepared.parent / "only_loop"),
                         "--image-size", "32"]) == 0
    assert "check: all" in capsys.readouterr().out


def _only(prepared: Path, tmp_path: Path, scene: str) -> Path:
    root = tmp_path / "root"
    root.mkdir()
    shutil.copytree(prepared / scene, root / scene)
    return root


def test_a_missing_frame_fails_with_one_line(prepared, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(counts.ROBOTCAR_FRAMES, TRAVERSAL, test_robotcar.N_IMAGES)
    root = _only(prepared, tmp_path, "loop")
    assert check_root(root, 32).ok
    seq_dir = root / "loop" / TRAVERSAL
    stamps, poses = read_prepared_poses(seq_dir / "poses.txt")
    (seq_dir / "images" / f"{stamps[5]}.png").unlink()
    write_prepared_poses(seq_dir / "poses.txt", np.delete(stamps, 5), np.delete(poses, 5, 0))
    [line] = _failures(root, 32)
    assert line.startswith(f"FAIL loop/{TRAVERSAL}: 11 frames, expected 12")
    assert prepare_main(["check", "--root", str(root), "--image-size", "32"]) == 1
    assert "check: 1 of" in capsys.readouterr().out


def test_a_wrong_image_size_fails_with_one_line(prepared, tmp_path):
    root = _only(prepared, tmp_path, "loop")
    seq_dir = root / "loop" / TRAVERSAL
    for path in read_sequence(seq_dir).image_paths:  # 128 x 171 rounding, in miniature
        Image.open(path).resize((41, 32)).save(path)
    meta = json.loads((seq_dir / "meta.json").read_text())
    meta["image_size"] = [32, 41]
    (seq_dir / "meta.json").write_text(json.dumps(meta))
    [line] = _failures(root, 32)
    assert line.startswith(f"FAIL loop/{TRAVERSAL}: images 32 x 41, expected 32 x 40")


def test_a_recording_in_another_frame_fails_with_one_line(prepared, tmp_path):
    root = _only(prepared, tmp_path, "4seasons_campus")
    seq_dir = root / "4seasons_campus" / "2021-01-07--13-12-23"
    stamps, poses = read_prepared_poses(seq_dir / "poses.txt")
    poses[:, :3, 3] += [690000.0, 5334000.0, 500.0]  # UTM among ENU
    write_prepared_poses(seq_dir / "poses.txt", stamps, poses)
    [line] = _failures(root, 32)
    assert line.startswith("FAIL 4seasons_campus: not one frame:")
    assert "2021-01-07--13-12-23" in line


def test_a_nan_pose_fails_with_one_line(prepared, tmp_path):
    root = _only(prepared, tmp_path, "cambridge_Fixture")
    seq_dir = root / "cambridge_Fixture" / "seq1"
    stamps, poses = read_prepared_poses(seq_dir / "poses.txt")
    poses[2, 1, 3] = np.nan
    write_prepared_poses(seq_dir / "poses.txt", stamps, poses)
    [line] = _failures(root, 9)
    assert line.startswith("FAIL cambridge_Fixture/seq1: ") and "non-finite" in line


def test_a_broken_training_pose_shows_in_the_split_statistics(prepared, tmp_path):
    root = _only(prepared, tmp_path, "7scenes_fixture")
    [train] = [p for p in sorted((root / "7scenes_fixture").glob("seq-*"))
               if json.loads((p / "meta.json").read_text())["split"] == "train"][:1]
    stamps, poses = read_prepared_poses(train / "poses.txt")
    poses[:, :3, 3] += 3e9 * (np.arange(len(poses)) == 0)[:, None]  # GreatCourt's broken line
    write_prepared_poses(train / "poses.txt", stamps, poses)
    failures = _failures(root, 16)
    assert any("translation std above 10000 m" in line for line in failures)
    assert any(line.startswith(f"FAIL 7scenes_fixture/{train.name}: jump of") for line in failures)


def test_published_counts_are_checked_per_split(prepared, tmp_path, monkeypatch):
    root = _only(prepared, tmp_path, "cambridge_Fixture")
    n_train = sum(len(v) for k, v in test_cambridge.FRAMES.items() if k == "seq1")
    monkeypatch.setitem(counts.CAMBRIDGE_FRAMES, "Fixture", (n_train, 3))
    assert check_root(root, 9).ok
    monkeypatch.setitem(counts.CAMBRIDGE_FRAMES, "Fixture", (n_train + 1, 3))
    [line] = _failures(root, 9)
    assert line.startswith("FAIL cambridge_Fixture train:") and "expected 6" in line


def test_the_recorded_counts_sum_to_the_documented_splits():
    """The Loop cross-day training split holds 6,204 frames, Full's 70,275 (docs/data.md)."""
    c = counts.ROBOTCAR_FRAMES
    assert c["2014-06-26-08-53-56"] + c["2014-06-26-09-24-58"] == 6204
    assert c["2014-11-28-12-07-13"] + c["2014-12-02-15-30-08"] == 70275


def test_reference_images_are_matched_to_their_own_timestamp(prepared, tmp_path, capsys):
    """A reference package made of the raw-prepared frames lines up (offset 0 everywhere); one
    whose labels are shifted by a frame is caught, with its offset."""
    root = _only(prepared, tmp_path, "loop")
    raw = read_sequence(root / "loop" / TRAVERSAL)
    pkg = tmp_path / "pkg" / TRAVERSAL / "stereo" / "centre_128"
    pkg.mkdir(parents=True)
    for path in raw.image_paths:
        shutil.copy(path, pkg / path.name)
    (tmp_path / "poses").mkdir()
    np.savetxt(tmp_path / "poses" / f"{TRAVERSAL}_tR.txt", raw.poses[:, :3, :].reshape(-1, 12))
    prepare_reference(tmp_path / "pkg", tmp_path / "poses", root, "ref", image_size=32,
                      progress=False)
    assert set(frame_offsets(root / "loop" / TRAVERSAL, root / "ref" / TRAVERSAL)) == {0}
    # shift: the image of frame k stored under the timestamp of frame k + 1
    seq_dir = root / "ref" / TRAVERSAL
    for a, b in reversed(list(zip(raw.image_paths[:-1], raw.image_paths[1:], strict=True))):
        shutil.copy(seq_dir / "images" / a.name, seq_dir / "images" / b.name)
    offsets = frame_offsets(root / "loop" / TRAVERSAL, seq_dir)
    assert offsets[1:] == [-1] * (len(offsets) - 1)
    assert prepare_main(["check", "--root", str(root), "--image-size", "32",
                         "--compare", "loop", "ref"]) == 1
    [line] = [x for x in capsys.readouterr().out.splitlines() if " vs loop:" in x]
    assert line.startswith(f"FAIL ref/{TRAVERSAL} vs loop: 1 of 12 sampled images")
