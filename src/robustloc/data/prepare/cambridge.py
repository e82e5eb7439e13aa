"""Cambridge Landmarks: the raw scene folders -> the prepared layout.

Scene folder (as downloaded and unzipped)::

    <raw>/<Scene>/dataset_train.txt    three header lines, then
    <raw>/<Scene>/dataset_test.txt     "seqN/frameXXXXX.png X Y Z W P Q R" per image
    <raw>/<Scene>/seqN/frameXXXXX.png

Pose convention of those lines: ``X Y Z`` is the camera centre ``c`` in the scene's world frame
and ``W P Q R`` the unit quaternion ``(w, x, y, z)`` of the world-to-camera rotation ``R_wc``
(the VisualSfM / NVM convention of the reconstruction the poses come from), so that a world
point ``p`` is at ``R_wc (p - c)`` in the camera frame (x right, y down, z forward). The
prepared camera-to-world pose is therefore ``[R_wc^T | c]``. DSAC*'s
``datasets/setup_cambridge.py`` (vislearn/dsacstar) reads the files the same way: it builds
``[R | -R c]`` from these lines, projects the reconstruction's 3D points with it, and stores its
inverse as the camera-to-world pose.

Output: ``<root>/cambridge_<Scene>/seqN/`` with the frame number as the timestamp, the frames
of a sequence ordered by number, images resized on the shorter side. ``meta.json`` records the
sequence's ``split`` (``train`` / ``test``); a sequence belongs to one split.

A line whose camera centre lies more than :data:`MAX_TRANSLATION` (10 km) from the scene's origin
is broken, not a pose: GreatCourt's ``dataset_train.txt`` line 1470 (``seq5/frame00297.png``)
has ``X Y Z`` of about 3e9 m (alexgkendall/caffe-posenet issue #24). DSAC*'s setup script drops
such lines by the same bound on the world-to-camera translation, whose norm is the centre's; here
each is named in one line, left out, and listed in its sequence's ``meta.json``
(``dropped_poses``), so that it cannot blow up the training split's translation statistics.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import torch

from robustloc.data.layout import TIMESTAMP_SECONDS, scene_lock
from robustloc.data.prepare.writer import RawSequence, select_raw_folders, write_sequence
from robustloc.geometry import matrix_to_quaternion, quaternion_to_matrix

log = logging.getLogger("robustloc.prepare")

SCENES = ("GreatCourt", "KingsCollege", "OldHospital", "ShopFacade", "StMarysChurch", "Street")
"""The six scenes of the dataset."""

SPLIT_FILES = {"train": "dataset_train.txt", "test": "dataset_test.txt"}
HEADER_LINES = 3
MAX_TRANSLATION = 1e4
"""Sanity bound (metres) on a camera centre's distance from the scene's origin."""
_NAME = re.compile(r"^(seq\d+)/frame(\d+)\.png$")
_WHAT = "seqN/frameXXXXX.png X Y Z W P Q R"
_LAYOUT = "a Cambridge Landmarks scene folder with dataset_train.txt, dataset_test.txt and seqN/"


@dataclass(frozen=True)
class Entry:
    """One image line: sequence, frame number, camera-to-world pose (4, 4), where it was read."""

    sequence: str
    frame: int
    pose: np.ndarray
    where: str


def _as_tensor(array: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.asarray(array, dtype=np.float64))


def scene_name(scene: str) -> str:
    """The prepared scene of a raw Cambridge scene: ``KingsCollege`` ->
    ``cambridge_KingsCollege``."""
    return f"cambridge_{scene}"


def line_to_pose(values: np.ndarray) -> np.ndarray:
    """``X Y Z W P Q R`` (7,) of a Cambridge line -> the camera-to-world pose (4, 4) float64."""
    q = np.asarray(values[3:7], dtype=np.float64)
    r_wc = quaternion_to_matrix(_as_tensor(q / np.linalg.norm(q))).numpy()
    pose = np.eye(4)
    pose[:3, :3] = r_wc.T
    pose[:3, 3] = values[:3]
    return pose


def pose_to_line_values(pose: np.ndarray) -> np.ndarray:
    """The inverse of :func:`line_to_pose`: camera-to-world (4, 4) -> ``X Y Z W P Q R`` (7,),
    with ``W >= 0``."""
    q = matrix_to_quaternion(_as_tensor(np.ascontiguousarray(pose[:3, :3].T))).numpy()
    q = q if q[0] >= 0 else -q
    return np.concatenate([pose[:3, 3], q])


def format_line(name: str, pose: np.ndarray) -> str:
    """One ``dataset_*.txt`` line for image ``name`` (``seqN/frameXXXXX.png``) at ``pose``."""
    return name + " " + " ".join(f"{v:.17g}" for v in pose_to_line_values(pose))


def read_dataset_file(path: str | os.PathLike) -> list[Entry]:
    """The image lines of a ``dataset_train.txt`` / ``dataset_test.txt``, in file order."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (expected {_LAYOUT})")
    entries = []
    with open(path) as f:
        for lineno, line in enumerate(f, 1):
            text = line.strip()
            if lineno <= HEADER_LINES or not text:
                continue
            parts = text.split()
            match = _NAME.match(parts[0])
            try:
                values = np.array([float(v) for v in parts[1:]], dtype=np.float64)
            except ValueError:
                values = np.array([])
            if match is None or values.shape != (7,) or not np.isfinite(values).all():
                raise ValueError(f"{path}:{lineno}: expected '{_WHAT}', got {text[:80]!r}")
            norm = np.linalg.norm(values[3:7])
            if abs(norm - 1.0) > 1e-3:
                raise ValueError(f"{path}:{lineno}: the quaternion W P Q R has norm {norm:.6g}, "
                                 "expected 1")
            entries.append(Entry(match.group(1), int(match.group(2)), line_to_pose(values),
                                 f"{path}:{lineno}"))
    if not entries:
        raise ValueError(f"{path}: no image line after the {HEADER_LINES} header lines "
                         f"(expected '{_WHAT}')")
    return entries


def is_sane(entry: Entry) -> bool:
    """Whether the camera centre of ``entry`` lies within :data:`MAX_TRANSLATION` of the origin."""
    return bool(np.linalg.norm(entry.pose[:3, 3]) <= MAX_TRANSLATION)


def scene_sequences(
    scene_dir: Path, dropped: dict[str, list[dict]] | None = None
) -> dict[str, tuple[str, list[Entry]]]:
    """``{sequence: (split, entries ordered by frame)}`` of a raw scene folder. Entries that fail
    :func:`is_sane` are logged, one line each, left out, and added to ``dropped[sequence]``."""
    out: dict[str, tuple[str, list[Entry]]] = {}
    for split, name in SPLIT_FILES.items():
        for entry in read_dataset_file(scene_dir / name):
            if not is_sane(entry):
                image = f"{entry.sequence}/frame{entry.frame:05d}.png"
                distance = float(np.linalg.norm(entry.pose[:3, 3]))
                log.warning("%s: %s dropped: its camera centre is %.3g m from the origin, beyond "
                            "the sanity bound of %g m (a broken line)", entry.where, image,
                            distance, MAX_TRANSLATION)
                if dropped is not None:
                    dropped.setdefault(entry.sequence, []).append(
                        {"image": image, "line": entry.where.rsplit("/", 1)[-1],
                         "translation": entry.pose[:3, 3].tolist()})
                continue
            held = out.setdefault(entry.sequence, (split, []))
            if held[0] != split:
                raise ValueError(f"{entry.where}: {entry.sequence} is also in "
                                 f"{SPLIT_FILES[held[0]]}; a sequence belongs to one split")
            held[1].append(entry)
    for seq, (_, entries) in out.items():
        entries.sort(key=lambda e: e.frame)
        for a, b in zip(entries, entries[1:], strict=False):
            if a.frame == b.frame:
                raise ValueError(f"{b.where}: {seq}/frame{b.frame:05d}.png is listed twice "
                                 f"(first at {a.where})")
    return out


def read_raw_sequence(scene_dir: Path, split: str, entries: list[Entry],
                      dropped: list[dict] | None = None) -> RawSequence:
    """The images ``entries`` of one raw sequence of ``scene_dir``; ``dropped`` lists the lines
    left out as broken (recorded in ``meta.json``)."""
    sources = [scene_dir / e.sequence / f"frame{e.frame:05d}.png" for e in entries]
    for entry, src in zip(entries, sources, strict=True):
        if not src.is_file():
            raise FileNotFoundError(f"{entry.where}: image {src} not found")
    meta = {
        TIMESTAMP_SECONDS: None,
        "camera": None,
        "raw": str(scene_dir / entries[0].sequence),
        "split": split,
        "dropped_poses": list(dropped or []),
        "timestamps": "frame number",
        "pose_frame": "camera-to-world in the scene's reconstruction frame (metres); from "
                      "X Y Z = camera centre, W P Q R = world-to-camera rotation",
    }
    return RawSequence(np.array([e.frame for e in entries], dtype=np.int64),
                       np.stack([e.pose for e in entries]), [str(s) for s in sources], meta)


def prepare_cambridge(
    raw_root: str | os.PathLike,
    out_root: str | os.PathLike,
    scenes: list[str] | None = None,
    image_size: int = 128,
    workers: int = 1,
    progress: bool = True,
) -> list[Path]:
    """Prepare the scenes of ``raw_root`` (default: all found) as
    ``out_root/cambridge_<Scene>``, one prepared sequence per ``seqN``."""
    names = select_raw_folders(raw_root, scenes, SPLIT_FILES["train"], "Cambridge Landmarks",
                               "scene", _LAYOUT, known_only=True)
    out = []
    for scene in names:
        scene_dir = Path(raw_root) / scene
        with scene_lock(Path(out_root) / scene_name(scene)):
            dropped: dict[str, list[dict]] = {}
            for seq, (split, entries) in sorted(scene_sequences(scene_dir, dropped).items()):
                out.append(write_sequence(
                    Path(out_root) / scene_name(scene) / seq,
                    partial(read_raw_sequence, scene_dir, split, entries, dropped.get(seq)),
                    {"source": "cambridge", "image_size": image_size}, (image_size,), workers,
                    progress))
    return out
