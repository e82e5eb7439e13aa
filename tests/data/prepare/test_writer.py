"""The writers' toolkit: which raw folders a preparer takes, and the one per-sequence scaffold
(:func:`~robustloc.data.prepare.writer.write_sequence`) every preparer writes through."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from robustloc.data.layout import read_sequence, sequence_defect
from robustloc.data.prepare.cambridge import prepare_cambridge
from robustloc.data.prepare.sevenscenes import prepare_sevenscenes
from robustloc.data.prepare.writer import RawSequence, select_raw_folders, write_sequence
from tests.data.prepare import test_cambridge, test_sevenscenes


def _raw(tmp_path, *scenes: str):
    for scene in scenes:
        (tmp_path / "raw" / scene).mkdir(parents=True)
        (tmp_path / "raw" / scene / "marker.txt").write_text("")
    (tmp_path / "raw" / "notes").mkdir(parents=True, exist_ok=True)  # no marker: not a scene
    return tmp_path / "raw"


def test_the_requested_folders_else_every_one_with_the_marker(tmp_path):
    raw = _raw(tmp_path, "b", "a")
    assert select_raw_folders(raw, None, "marker.txt", "Set", "scene") == ["a", "b"]
    assert select_raw_folders(raw, ["b"], "marker.txt", "Set", "scene") == ["b"]
    # Unchecked, a requested folder is the preparer's to find (and name when missing) ...
    assert select_raw_folders(tmp_path / "absent", ["x"], "marker.txt", "Set", "scene") == ["x"]
    # ... checked, one without the marker is named with what there is.
    with pytest.raises(FileNotFoundError,
                       match=r"raw/notes: not a Set scene folder with marker.txt \(found: a, b\)$"):
        select_raw_folders(raw, ["a", "notes"], "marker.txt", "Set", "scene", known_only=True)


def test_no_folder_with_the_marker_is_one_line_naming_the_root(tmp_path):
    raw = _raw(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"raw: no recording folder with marker.txt found$"):
        select_raw_folders(raw, None, "marker.txt", "Set", "recording")
    with pytest.raises(FileNotFoundError,
                       match=r"raw: no scene folder with marker.txt \(expected a layout\)$"):
        select_raw_folders(raw, [], "marker.txt", "Set", "scene", "a layout")
    with pytest.raises(FileNotFoundError, match="raw Set folder not found"):
        select_raw_folders(tmp_path / "absent", None, "marker.txt", "Set", "scene")


def test_a_sequence_is_written_once_and_then_skipped_before_its_raw_one_is_read(tmp_path):
    sources = []
    for k in range(2):
        sources.append(str(tmp_path / f"raw{k}.png"))
        Image.fromarray(np.full((20, 30, 3), 50 * k, np.uint8)).save(sources[-1])
    poses = np.tile(np.eye(4), (2, 1, 1))
    poses[:, 0, 3] = [1.5, -2.0]
    raw = RawSequence(np.array([5, 9], dtype=np.int64), poses, sources, {"raw": "here"})
    seq_dir = tmp_path / "scene" / "seq"
    options = {"source": "test", "image_size": 10}
    assert write_sequence(seq_dir, lambda: raw, options, (10,), progress=False) == seq_dir
    seq = read_sequence(seq_dir)
    assert seq.timestamps.tolist() == [5, 9] and seq.poses[:, 0, 3].tolist() == [1.5, -2.0]
    assert seq.meta == {"source": "test", "image_size": [10, 15], "raw": "here"}
    assert int(np.asarray(Image.open(seq.image_paths[1]))[5, 7, 0]) == 50

    def unread() -> RawSequence:
        raise AssertionError("a finished sequence's raw one was read")

    assert write_sequence(seq_dir, unread, options, (10,), progress=False) == seq_dir


@pytest.mark.parametrize("source", ["7scenes", "cambridge"])
def test_a_rerun_repairs_a_damaged_finished_sequence(source, tmp_path):
    raw, out = tmp_path / "raw", tmp_path / "out"
    if source == "7scenes":
        test_sevenscenes.write_scene(raw)
        prepare = prepare_sevenscenes
        seq_dir, size = out / "7scenes_chess" / "seq-02", 16
    else:
        test_cambridge.write_scene(raw)
        prepare = prepare_cambridge
        seq_dir, size = out / "cambridge_KingsCollege" / "seq1", 9
    prepare(raw, out, image_size=size, progress=False)
    image = read_sequence(seq_dir).image_paths[-1]
    content = image.read_bytes()
    image.unlink()  # a finished sequence (meta.json there) with one image gone
    prepare(raw, out, image_size=size, progress=False)
    assert sequence_defect(seq_dir) is None and image.read_bytes() == content
