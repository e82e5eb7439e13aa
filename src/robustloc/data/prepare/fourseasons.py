"""4Seasons: raw recordings -> the prepared layout.

Recording folder (as downloaded)::

    <recording>/undistorted_images/cam0/<ts_ns>.png   left camera, undistorted (8-bit grey)
    <recording>/times.txt          "frame_id timestamp_s exposure_ms"; frame_id = <ts_ns>
    <recording>/GNSSPoses.txt      keyframes only: "# header", then
                                   "ts_ns, tx, ty, tz, qx, qy, qz, qw, scale, fusion_quality, v3"
    <recording>/result.txt         VIO pose of every tracked frame: "ts_s tx ty tz qx qy qz qw"
    <recording>/Transformations.txt

Output frame: poses are cam0-to-world in the world frame of ``GNSSPoses.txt``, the metric frame
of the dataset's fused VIO + RTK-GNSS reference poses (4Seasons states that its reference poses
are globally consistent across the recordings of an environment). ``Transformations.txt``, which
relates that frame to ECEF and the camera to the IMU, is not applied; its text is kept in
``meta.json`` (key ``transformations``). A keyframe gets its GNSS pose; any other frame with a VIO
pose gets the pose chained from the nearest preceding keyframe (the first keyframe for frames
before it) with the VIO relative motion, its translation multiplied by that keyframe's scale:
``P_f = G_k [R_k^T R_f | s_k R_k^T (t_f - t_k)]`` where ``V = [R | t]`` are the VIO poses.
Frames with neither are reported and skipped. Grey images are stored as RGB (three equal
channels). The output sequence of ``recording_2020-10-08_09-30-57`` is named
``2020-10-08--09-30-57``, the paper's spelling.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from robustloc.data.images import copy_resized
from robustloc.data.layout import TIMESTAMP_SECONDS, image_path
from robustloc.data.prepare.writer import (
    begin_sequence,
    common_image_size,
    finish_sequence,
    is_finished,
    list_raw_folders,
    run_parallel,
)
from robustloc.textfiles import read_lines

log = logging.getLogger("robustloc.prepare")

MATCH_TOLERANCE_NS = 2_000_000
_LAYOUT = (
    "a 4Seasons recording with undistorted_images/cam0/, times.txt, GNSSPoses.txt, result.txt "
    "and Transformations.txt"
)
_NAME = re.compile(r"(\d{4}-\d{2}-\d{2})[_-]+(\d{2}-\d{2}-\d{2})$")


def sequence_name(recording: str) -> str:
    """The paper's name of a recording folder: ``recording_2020-10-08_09-30-57`` ->
    ``2020-10-08--09-30-57``; other names are kept."""
    match = _NAME.search(recording)
    return f"{match.group(1)}--{match.group(2)}" if match else recording


def _seconds_to_ns(text: str) -> int:
    """Exact integer nanoseconds of a decimal seconds string (no float rounding)."""
    whole, _, frac = text.partition(".")
    if not whole.lstrip("-").isdigit() or (frac and not frac.isdigit()):
        raise ValueError(text)
    return int(whole) * 1_000_000_000 + int((frac + "000000000")[:9])


def _rows(path: Path, n_cols: int, what: str) -> list[list[str]]:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (expected {_LAYOUT})")
    rows = []
    for lineno, line in enumerate(read_lines(path), 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        parts = [p for p in re.split(r"[,\s]+", text) if p]
        if len(parts) != n_cols:
            raise ValueError(
                f"{path}:{lineno}: expected {n_cols} values ({what}), got {text!r}"
            )
        rows.append(parts)
    if not rows:
        raise ValueError(f"{path}: no data rows (expected {what})")
    return rows


def _tq_to_poses(values: np.ndarray) -> np.ndarray:
    """(N, 7) ``tx ty tz qx qy qz qw`` -> (N, 4, 4)."""
    poses = np.tile(np.eye(4), (len(values), 1, 1))
    quats = values[:, 3:7]
    norms = np.linalg.norm(quats, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        raise ValueError("quaternion not of unit norm")
    poses[:, :3, :3] = Rotation.from_quat(quats).as_matrix()
    poses[:, :3, 3] = values[:, :3]
    return poses


def read_times(path: str | os.PathLike) -> np.ndarray:
    """Frame ids (N,) int64 (ns) of ``times.txt``, in file order."""
    path = Path(path)
    rows = _rows(path, 3, "frame_id timestamp_s exposure_ms")
    try:
        ids = np.array([int(r[0]) for r in rows], dtype=np.int64)
    except ValueError:
        raise ValueError(f"{path}: frame_id must be an integer (nanoseconds)") from None
    if np.any(np.diff(ids) <= 0):
        raise ValueError(f"{path}: frame ids must be strictly increasing")
    return ids


def read_gnss_poses(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keyframes of ``GNSSPoses.txt``: ts (K,) int64 ns, poses (K, 4, 4), scale (K,)."""
    path = Path(path)
    what = "ts_ns, tx, ty, tz, qx, qy, qz, qw, scale, fusion_quality, v3"
    rows = _rows(path, 11, what)
    try:
        stamps = np.array([int(r[0]) for r in rows], dtype=np.int64)
        values = np.array([[float(v) for v in r[1:9]] for r in rows], dtype=np.float64)
        poses = _tq_to_poses(values[:, :7])
    except ValueError as exc:
        raise ValueError(f"{path}: expected rows of {what} ({exc})") from None
    if np.any(np.diff(stamps) <= 0):
        raise ValueError(f"{path}: keyframe timestamps must be strictly increasing")
    if not (values[:, 7] > 0).all():
        raise ValueError(f"{path}: every keyframe scale must be positive")
    return stamps, poses, values[:, 7]


def read_vio(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``result.txt``: ts (M,) int64 ns (parsed exactly from seconds) and poses (M, 4, 4)."""
    path = Path(path)
    what = "ts_s tx ty tz qx qy qz qw"
    rows = _rows(path, 8, what)
    try:
        stamps = np.array([_seconds_to_ns(r[0]) for r in rows], dtype=np.int64)
        poses = _tq_to_poses(np.array([[float(v) for v in r[1:8]] for r in rows]))
    except ValueError as exc:
        raise ValueError(f"{path}: expected rows of {what} ({exc})") from None
    return stamps, poses


def match_frames(frames: np.ndarray, stamps: np.ndarray, tolerance: int) -> np.ndarray:
    """Index into sorted ``frames`` of the frame nearest each of ``stamps``; -1 beyond tolerance."""
    right = np.clip(np.searchsorted(frames, stamps), 0, len(frames) - 1)
    left = np.clip(right - 1, 0, len(frames) - 1)
    pos = np.where(np.abs(stamps - frames[left]) <= np.abs(frames[right] - stamps), left, right)
    return np.where(np.abs(frames[pos] - stamps) <= tolerance, pos, -1)


def chain_poses(
    frames: np.ndarray,
    vio_index: np.ndarray,
    vio_poses: np.ndarray,
    kf_index: np.ndarray,
    kf_poses: np.ndarray,
    kf_scale: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Metric pose of every frame that has one.

    ``frames`` (N,) sorted frame ids; ``vio_index`` (M,) frame index of each VIO pose
    ``vio_poses`` (M, 4, 4); ``kf_index`` (K,) frame index of each keyframe GNSS pose
    ``kf_poses`` (K, 4, 4) with VIO-to-metric ``kf_scale`` (K,). Returns ``(has (N,) bool,
    poses (has.sum(), 4, 4))``.
    """
    n = len(frames)
    vio = np.full((n, 4, 4), np.nan)
    vio[vio_index] = vio_poses
    has_vio = np.zeros(n, dtype=bool)
    has_vio[vio_index] = True
    out = np.full((n, 4, 4), np.nan)
    out[kf_index] = kf_poses
    anchors = np.array(sorted(i for i in kf_index if has_vio[i]), dtype=np.int64)
    kf_of = dict(zip(kf_index.tolist(), range(len(kf_index)), strict=True))
    if len(anchors):
        for f in np.flatnonzero(has_vio & np.isnan(out[:, 0, 0])):
            a = anchors[max(0, np.searchsorted(anchors, f, side="right") - 1)]
            k = kf_of[int(a)]
            rel = np.linalg.inv(vio[a]) @ vio[f]
            rel[:3, 3] *= kf_scale[k]
            out[f] = kf_poses[k] @ rel
    has = ~np.isnan(out[:, 0, 0])
    return has, out[has]


def prepare_recording(
    recording: str | os.PathLike,
    seq_dir: str | os.PathLike,
    image_size: int = 128,
    workers: int = 1,
    progress: bool = True,
) -> Path:
    """Prepare one raw recording folder into the sequence folder ``seq_dir`` (resumable)."""
    recording, seq_dir = Path(recording), Path(seq_dir)
    if is_finished(seq_dir):
        log.info("%s: already prepared, skipped", seq_dir)
        return seq_dir
    if not recording.is_dir():
        raise FileNotFoundError(f"{recording}: not found (expected {_LAYOUT})")
    transformations = recording / "Transformations.txt"
    if not transformations.is_file():
        raise FileNotFoundError(f"{transformations}: not found (expected {_LAYOUT})")
    times_file = recording / "times.txt"
    frames = read_times(times_file)
    cam0 = recording / "undistorted_images" / "cam0"
    if not cam0.is_dir():
        raise FileNotFoundError(f"{cam0}: not found (expected {_LAYOUT})")
    on_disk = {int(p.stem) for p in cam0.glob("*.png") if p.stem.isdigit()}
    listed = set(frames.tolist())
    if on_disk != listed:
        example = (f"{min(listed - on_disk)}.png missing" if listed - on_disk
                   else f"{min(on_disk - listed)}.png not listed")
        raise ValueError(
            f"{times_file}: lists {len(listed)} frames but {cam0} holds {len(on_disk)} images "
            f"({example}); expected the same set"
        )
    kf_ts, kf_poses, kf_scale = read_gnss_poses(recording / "GNSSPoses.txt")
    vio_ts, vio_poses = read_vio(recording / "result.txt")
    vio_index = match_frames(frames, vio_ts, MATCH_TOLERANCE_NS)
    kf_index = match_frames(frames, kf_ts, 0)
    if (kf_index < 0).any():
        log.warning("%s: %d keyframes match no frame of times.txt; ignored",
                    recording, int((kf_index < 0).sum()))
    good_kf = kf_index >= 0
    if not good_kf.any():
        raise ValueError(f"{recording / 'GNSSPoses.txt'}: no keyframe matches a frame of times.txt")
    good_vio = vio_index >= 0
    has, poses = chain_poses(frames, vio_index[good_vio], vio_poses[good_vio],
                             kf_index[good_kf], kf_poses[good_kf], kf_scale[good_kf])
    if not has.all():
        log.warning("%s: %d of %d frames have neither a GNSS nor a VIO pose; skipped",
                    recording, int((~has).sum()), len(frames))
    kept = frames[has]
    begin_sequence(seq_dir, {"source": "4seasons", "image_size": image_size})
    tasks = [(str(cam0 / f"{ts}.png"), str(image_path(seq_dir, ts)), image_size)
             for ts in kept.tolist()]
    sizes = run_parallel(copy_resized, tasks, workers, desc=seq_dir.name, progress=progress)
    meta = {
        "source": "4seasons",
        TIMESTAMP_SECONDS: 1e-9,
        "image_size": common_image_size(seq_dir, sizes),
        "camera": None,
        "raw": str(recording),
        "skipped_without_pose": int((~has).sum()),
        "keyframes": int(good_kf.sum()),
        "pose_frame": "cam0-to-world in the GNSSPoses.txt world frame (metres)",
        "transformations": transformations.read_text(),
    }
    finish_sequence(seq_dir, kept, poses, meta)
    return seq_dir


def find_recordings(raw_root: str | os.PathLike) -> list[str]:
    """Names of the folders under ``raw_root`` that hold a ``times.txt``."""
    return list_raw_folders(raw_root, "times.txt", "4Seasons")


def prepare_fourseasons(
    raw_root: str | os.PathLike,
    out_root: str | os.PathLike,
    scene: str,
    recordings: list[str] | None = None,
    image_size: int = 128,
    workers: int = 1,
    progress: bool = True,
) -> list[Path]:
    """Prepare recordings of ``raw_root`` (default: all) as ``out_root/scene/<paper name>``."""
    names = recordings or find_recordings(raw_root)
    if not names:
        raise FileNotFoundError(f"{raw_root}: no recording folder with times.txt found")
    return [
        prepare_recording(Path(raw_root) / name, Path(out_root) / scene / sequence_name(name),
                          image_size, workers, progress)
        for name in names
    ]
