"""The writers' toolkit: which raw folders a preparer takes."""

from __future__ import annotations

import pytest

from robustloc.data.prepare.writer import select_raw_folders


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
