"""Microsoft 7-Scenes: the raw scene folders -> the prepared layout.

Scene folder (as downloaded and unzipped, the sequence archives inside it unzipped too)::

    <raw>/<scene>/TrainSplit.txt              "sequence1", "sequence2", ... one per line
    <raw>/<scene>/TestSplit.txt
    <raw>/<scene>/seq-XX/frame-XXXXXX.color.png   640 x 480 RGB, 30 Hz
    <raw>/<scene>/seq-XX/frame-XXXXXX.pose.txt    4 x 4 camera-to-world, metres
    <raw>/<scene>/seq-XX/frame-XXXXXX.depth.png   ignored

Output: ``<root>/7scenes_<scene>/seq-XX/`` with the frame number as the timestamp. The poses are
the dataset's camera-to-world matrices (the frame of the scene's KinectFusion reconstruction),
with the rotation part projected onto the nearest rotation (the largest correction is kept in
``meta.json``); ``meta.json`` also records the sequence's ``split`` (``train`` / ``test``) as
the split files name it.
"""

from __future__ import annotations

import os
import re
from functools import partial
from pathlib import Path

import numpy as np

from robustloc.data.layout import TIMESTAMP_SECONDS, scene_lock
from robustloc.data.prepare.writer import RawSequence, select_raw_folders, write_sequence

SCENES = ("chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs")
"""The seven official scenes."""

SPLIT_FILES = {"train": "TrainSplit.txt", "test": "TestSplit.txt"}
MAX_ROTATION_DEFECT = 1e-2
_SPLIT_LINE = re.compile(r"^(?:sequence|seq-?)(\d+)$", re.IGNORECASE)
_FRAME = re.compile(r"^frame-(\d+)\.color\.png$")
_LAYOUT = ("a 7-Scenes scene folder with TrainSplit.txt, TestSplit.txt and unzipped "
           "seq-XX/frame-XXXXXX.color.png + frame-XXXXXX.pose.txt")


def scene_name(scene: str) -> str:
    """The prepared scene of a raw 7-Scenes scene: ``chess`` -> ``7scenes_chess``."""
    return f"7scenes_{scene}"


def read_split(path: str | os.PathLike) -> list[str]:
    """Sequence folder names ``seq-XX`` listed by a ``TrainSplit.txt`` / ``TestSplit.txt``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (expected {_LAYOUT})")
    names = []
    with open(path) as f:
        for lineno, line in enumerate(f, 1):
            text = line.strip()
            if not text:
                continue
            match = _SPLIT_LINE.match(text)
            if match is None:
                raise ValueError(f"{path}:{lineno}: expected a sequence such as 'sequence1', "
                                 f"got {text[:60]!r}")
            names.append(f"seq-{int(match.group(1)):02d}")
    if not names:
        raise ValueError(f"{path}: names no sequence")
    return names


def read_pose(path: str | os.PathLike) -> np.ndarray:
    """One ``frame-XXXXXX.pose.txt``: the 4 x 4 camera-to-world matrix, float64, as written."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: pose file not found (expected next to the .color.png)")
    rows = []
    with open(path) as f:
        for lineno, line in enumerate(f, 1):
            text = line.strip()
            if not text:
                continue
            try:
                values = [float(v) for v in text.split()]
            except ValueError:
                values = []
            if len(values) != 4 or not np.isfinite(values).all():
                raise ValueError(f"{path}:{lineno}: expected 4 finite numbers (a row of the 4x4 "
                                 f"camera-to-world matrix), got {text[:60]!r}")
            rows.append(values)
    if len(rows) != 4:
        raise ValueError(f"{path}: expected 4 rows of a 4x4 matrix, got {len(rows)}")
    pose = np.array(rows, dtype=np.float64)
    if not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise ValueError(f"{path}:4: expected the last row 0 0 0 1, got {pose[3].tolist()}")
    return pose


def nearest_rotation(pose: np.ndarray) -> tuple[np.ndarray, float]:
    """``pose`` (4, 4) with its rotation replaced by the nearest rotation matrix (SVD), and the
    largest absolute change of a matrix entry."""
    u, _, vt = np.linalg.svd(pose[:3, :3])
    rotation = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    out = pose.copy()
    out[:3, :3] = rotation
    return out, float(np.abs(rotation - pose[:3, :3]).max())


def list_frames(seq_dir: Path) -> list[int]:
    """Sorted frame numbers of the ``frame-XXXXXX.color.png`` of a raw sequence folder."""
    frames = sorted(int(m.group(1)) for p in seq_dir.iterdir()
                    if (m := _FRAME.match(p.name)) is not None)
    if not frames:
        raise FileNotFoundError(f"{seq_dir}: no frame-XXXXXX.color.png (expected {_LAYOUT})")
    return frames


def read_raw_sequence(raw_seq: Path, split: str) -> RawSequence:
    """The frames of one raw ``seq-XX`` folder, each pose's rotation projected onto the nearest
    rotation (:func:`nearest_rotation`; more than :data:`MAX_ROTATION_DEFECT` off is an error)."""
    if not raw_seq.is_dir():
        archive = raw_seq.with_suffix(".zip")
        hint = f"; unzip {archive} first" if archive.is_file() else f" (expected {_LAYOUT})"
        raise FileNotFoundError(f"{raw_seq}: sequence folder not found{hint}")
    frames = list_frames(raw_seq)
    orphans = sorted(p.name for p in raw_seq.glob("frame-*.pose.txt")
                     if not (raw_seq / p.name.replace(".pose.txt", ".color.png")).is_file())
    if orphans:
        missing = orphans[0].replace(".pose.txt", ".color.png")
        raise FileNotFoundError(f"{raw_seq / missing}: image missing for {orphans[0]}")
    poses, defect = [], 0.0
    for frame in frames:
        pose, change = nearest_rotation(read_pose(raw_seq / f"frame-{frame:06d}.pose.txt"))
        if change > MAX_ROTATION_DEFECT:
            raise ValueError(f"{raw_seq / f'frame-{frame:06d}.pose.txt'}: the rotation part is "
                             f"not a rotation (off by {change:.3g})")
        poses.append(pose)
        defect = max(defect, change)
    meta = {
        TIMESTAMP_SECONDS: 1 / 30,
        "camera": None,
        "raw": str(raw_seq),
        "split": split,
        "timestamps": "frame number (30 Hz)",
        "pose_frame": "camera-to-world in the scene's reconstruction frame (metres)",
        "rotation_orthonormalised_by": defect,
    }
    return RawSequence(np.array(frames, dtype=np.int64), np.stack(poses),
                       [str(raw_seq / f"frame-{f:06d}.color.png") for f in frames], meta)


def scene_splits(scene_dir: Path) -> dict[str, str]:
    """``{sequence: "train" | "test"}`` from the split files of a raw scene folder."""
    out: dict[str, str] = {}
    for split, name in SPLIT_FILES.items():
        for seq in read_split(scene_dir / name):
            if seq in out:
                raise ValueError(f"{scene_dir / name}: {seq} is also in "
                                 f"{SPLIT_FILES[out[seq]]}; a sequence belongs to one split")
            out[seq] = split
    return out


def prepare_sevenscenes(
    raw_root: str | os.PathLike,
    out_root: str | os.PathLike,
    scenes: list[str] | None = None,
    image_size: int = 128,
    workers: int = 1,
    progress: bool = True,
) -> list[Path]:
    """Prepare the scenes of ``raw_root`` (default: all found) as ``out_root/7scenes_<scene>``,
    every sequence that a split file names."""
    names = select_raw_folders(raw_root, scenes, SPLIT_FILES["train"], "7-Scenes", "scene",
                               _LAYOUT, known_only=True)
    out = []
    for scene in names:
        scene_dir = Path(raw_root) / scene
        with scene_lock(Path(out_root) / scene_name(scene)):
            for seq, split in sorted(scene_splits(scene_dir).items()):
                out.append(write_sequence(
                    Path(out_root) / scene_name(scene) / seq,
                    partial(read_raw_sequence, scene_dir / seq, split),
                    {"source": "7scenes", "image_size": image_size}, (image_size,), workers,
                    progress))
    return out
