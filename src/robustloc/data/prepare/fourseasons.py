"""4Seasons: raw recordings -> the prepared layout, every recording of an environment in one
metric frame.

Recording folder (as downloaded)::

    <recording>/undistorted_images/cam0/<ts_ns>.png   left camera, undistorted (8-bit grey)
    <recording>/times.txt          "frame_id timestamp_s exposure_ms"; frame_id = <ts_ns>
    <recording>/GNSSPoses.txt      keyframes only: "# header", then
                                   "ts_ns, tx, ty, tz, qx, qy, qz, qw, scale[, quality[, v3]]"
    <recording>/result.txt         VIO pose of every tracked frame: "ts_s tx ty tz qx qy qz qw"
    <recording>/Transformations.txt  "# <name>: ..." blocks, each followed by one line of values

The dataset's README (pmwenzel/4seasons-dataset) defines the frames: ``GNSSPoses.txt`` holds 7-DoF
keyframe poses ``G_k = [R_k | t_k]`` (cam0-to-world) in the recording's own SLAM world, with a
per-keyframe ``scale`` ``s_k``; ``Transformations.txt`` holds, per recording,
``transform_S_AS`` (SLAM scale to metric), ``transform_w_gpsw`` (local GPS world, ENU, to the
visual world) and ``transform_e_gpsw`` (that ENU frame to ECEF), each ``tx, ty, tz, qx, qy, qz,
qw``. A SLAM-world point ``x`` is at ``T_e_gpsw inv(T_w_gpsw) T_S_AS diag(s_k, s_k, s_k, 1) x``
in ECEF. So keyframe ``k`` is at ``E_k = M [R_k | s_k t_k]`` with the rigid
``M = T_e_gpsw inv(T_w_gpsw) T_S_AS``; libartipy (Artisense-ai/libartipy), the dataset's library,
applies the scale after ``transform_S_AS`` instead, which is the same whenever that block has no
translation (as in the README's example). Any other frame with a VIO pose ``V_f`` is chained from
the nearest preceding keyframe (the first keyframe for frames before it) as the dataset's
``framewise_poses.py`` (NiclasZeller/4seasons_tools) does: ``P_f = E_k rel``,
``rel = inv(V_k) V_f`` with its translation multiplied by ``s_k``. Rotations are projected back
onto SO(3) (the quaternions of the files are rounded).

Output frame: ECEF is re-expressed in one local metric frame per environment (prepared scene):
the ENU frame of a reference recording, ``inv(T_e_gpsw_ref) E`` (``transform_e_gpsw`` is by
definition ENU at that recording's GPS origin). The reference is the one already recorded in the
scene's prepared sequences (``meta.json``, key ``frame``), or else the first recording (by name)
of the run, so that recordings prepared in several runs share it. ``meta.json`` records the
reference, its origin in ECEF and the blocks used. Frames with neither a keyframe nor a VIO pose
are reported and skipped, as are rows of ``GNSSPoses.txt`` and ``result.txt`` with non-finite
values (libartipy skips such keyframes too). Grey images are stored as RGB (three equal
channels). The output sequence of ``recording_2020-10-08_09-30-57`` is named
``2020-10-08--09-30-57``, the paper's spelling.
"""

from __future__ import annotations

import json
import logging
import os
import re
from decimal import Decimal, InvalidOperation
from functools import partial
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from robustloc.data.layout import META_FILE, TIMESTAMP_SECONDS
from robustloc.data.prepare.writer import RawSequence, select_raw_folders, write_sequence
from robustloc.textfiles import read_lines

log = logging.getLogger("robustloc.prepare")

MATCH_TOLERANCE_NS = 2_000_000
"""A ``result.txt`` row belongs to the nearest frame within 2 ms (as ``framewise_poses.py``)."""
CHAIN_BLOCKS = ("transform_S_AS", "transform_w_gpsw", "transform_e_gpsw")
"""The blocks of ``Transformations.txt`` that take the SLAM world to ECEF."""
_LAYOUT = (
    "a 4Seasons recording with undistorted_images/cam0/, times.txt, GNSSPoses.txt, result.txt "
    "and Transformations.txt"
)
_NAME = re.compile(r"(\d{4}-\d{2}-\d{2})[_-]+(\d{2}-\d{2}-\d{2})$")
_GNSS_WHAT = "ts_ns, tx, ty, tz, qx, qy, qz, qw, scale[, fusion_quality[, v3]]"


def sequence_name(recording: str) -> str:
    """The paper's name of a recording folder: ``recording_2020-10-08_09-30-57`` ->
    ``2020-10-08--09-30-57``; other names are kept."""
    match = _NAME.search(recording)
    return f"{match.group(1)}--{match.group(2)}" if match else recording


def _seconds_to_ns(text: str) -> int:
    """Exact integer nanoseconds of a seconds string, decimal or exponent notation."""
    try:
        value = Decimal(text)
    except InvalidOperation:
        raise ValueError(text) from None
    if not value.is_finite():
        raise ValueError(text)
    return int((value * 1_000_000_000).to_integral_value())


def _rows(path: Path, n_cols: tuple[int, ...], what: str) -> list[tuple[int, list[str]]]:
    """``(line number, fields)`` of the data lines of ``path``, each with a count in ``n_cols``."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (expected {_LAYOUT})")
    rows = []
    for lineno, line in enumerate(read_lines(path), 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        parts = [p for p in re.split(r"[,\s]+", text) if p]
        if len(parts) not in n_cols:
            counts = " or ".join(str(n) for n in n_cols)
            raise ValueError(f"{path}:{lineno}: expected {counts} values ({what}), got {text!r}")
        rows.append((lineno, parts))
    if not rows:
        raise ValueError(f"{path}: no data rows (expected {what})")
    return rows


def tq_to_poses(values: np.ndarray) -> np.ndarray:
    """(N, 7) ``tx ty tz qx qy qz qw`` -> (N, 4, 4); the quaternions are normalised (they are
    written rounded) and must be of unit norm to 1e-3."""
    values = np.asarray(values, dtype=np.float64).reshape(-1, 7)
    poses = np.tile(np.eye(4), (len(values), 1, 1))
    norms = np.linalg.norm(values[:, 3:7], axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        raise ValueError("quaternion not of unit norm")
    poses[:, :3, :3] = Rotation.from_quat(values[:, 3:7]).as_matrix()
    poses[:, :3, 3] = values[:, :3]
    return poses


def read_times(path: str | os.PathLike) -> np.ndarray:
    """Frame ids (N,) int64 (ns) of ``times.txt``, in file order."""
    path = Path(path)
    rows = _rows(path, (3,), "frame_id timestamp_s exposure_ms")
    try:
        ids = np.array([int(r[0]) for _, r in rows], dtype=np.int64)
    except ValueError:
        raise ValueError(f"{path}: frame_id must be an integer (nanoseconds)") from None
    if np.any(np.diff(ids) <= 0):
        raise ValueError(f"{path}: frame ids must be strictly increasing")
    return ids


def read_gnss_poses(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Keyframes of ``GNSSPoses.txt``: ts (K,) int64 ns, poses (K, 4, 4) in the SLAM world,
    scale (K,), and the number of rows skipped for non-finite values.

    Rows of 9, 10 or 11 values are read (the last two columns carry nothing used here).
    """
    path = Path(path)
    rows = _rows(path, (9, 10, 11), _GNSS_WHAT)
    stamps, values, skipped = [], [], 0
    for lineno, parts in rows:
        try:
            stamp = int(parts[0])
            row = [float(v) for v in parts[1:9]]
        except ValueError:
            raise ValueError(f"{path}:{lineno}: expected {_GNSS_WHAT}, got "
                             f"{' '.join(parts)[:80]!r}") from None
        if not np.isfinite(row).all():
            skipped += 1
            continue
        if row[7] <= 0:
            raise ValueError(f"{path}:{lineno}: scale {row[7]} must be positive")
        stamps.append(stamp)
        values.append(row)
    if not stamps:
        raise ValueError(f"{path}: no row with finite values (expected {_GNSS_WHAT})")
    stamps = np.asarray(stamps, dtype=np.int64)
    if np.any(np.diff(stamps) <= 0):
        raise ValueError(f"{path}: keyframe timestamps must be strictly increasing")
    values = np.asarray(values, dtype=np.float64)
    try:
        poses = tq_to_poses(values[:, :7])
    except ValueError as exc:
        raise ValueError(f"{path}: expected rows of {_GNSS_WHAT} ({exc})") from None
    return stamps, poses, values[:, 7], skipped


def read_vio(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, int]:
    """``result.txt``: ts (M,) int64 ns (parsed exactly from seconds, decimal or exponent
    notation), poses (M, 4, 4), and the number of rows skipped for non-finite values."""
    path = Path(path)
    what = "ts_s tx ty tz qx qy qz qw"
    stamps, values, skipped = [], [], 0
    for lineno, parts in _rows(path, (8,), what):
        try:
            stamp = _seconds_to_ns(parts[0])
            row = [float(v) for v in parts[1:8]]
        except ValueError:
            raise ValueError(f"{path}:{lineno}: expected {what}, got "
                             f"{' '.join(parts)[:80]!r}") from None
        if not np.isfinite(row).all():
            skipped += 1
            continue
        stamps.append(stamp)
        values.append(row)
    try:
        poses = tq_to_poses(np.asarray(values))
    except ValueError as exc:
        raise ValueError(f"{path}: expected rows of {what} ({exc})") from None
    return np.asarray(stamps, dtype=np.int64), poses, skipped


def read_transformations(path: str | os.PathLike) -> dict[str, list[float]]:
    """The blocks of ``Transformations.txt``: ``{name: values}`` for every ``# name: ...`` header
    followed by a line of numbers (``tx, ty, tz, qx, qy, qz, qw`` for a transform)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (expected {_LAYOUT})")
    blocks: dict[str, list[float]] = {}
    name = None
    for lineno, line in enumerate(read_lines(path), 1):
        text = line.strip()
        if not text:
            continue
        if text.startswith("#"):
            name = text.lstrip("#").split(":")[0].strip()
            continue
        if name is None:
            raise ValueError(f"{path}:{lineno}: values before any '# <name>:' header")
        try:
            blocks[name] = [float(v) for v in re.split(r"[,\s]+", text) if v]
        except ValueError:
            raise ValueError(f"{path}:{lineno}: expected numbers for {name}, got "
                             f"{text[:80]!r}") from None
        name = None
    for block in CHAIN_BLOCKS:
        if block not in blocks or len(blocks[block]) != 7:
            raise ValueError(f"{path}: expected a block '# {block}' with tx, ty, tz, qx, qy, qz, "
                             f"qw (the dataset's Transformations.txt)")
        if not np.isfinite(blocks[block]).all():
            raise ValueError(f"{path}: {block} has non-finite values")
    return blocks


def slam_to_ecef(blocks: dict[str, list[float]]) -> np.ndarray:
    """The rigid ``T_e_gpsw inv(T_w_gpsw) T_S_AS`` (4, 4) of a recording's blocks."""
    try:
        t_s, t_w, t_e = (tq_to_poses(blocks[b])[0] for b in CHAIN_BLOCKS)
    except ValueError as exc:
        raise ValueError(f"Transformations.txt: {exc}") from None
    return t_e @ np.linalg.inv(t_w) @ t_s


def enu_frame(blocks: dict[str, list[float]]) -> np.ndarray:
    """``transform_e_gpsw`` (4, 4): the recording's ENU frame to ECEF."""
    return tq_to_poses(blocks["transform_e_gpsw"])[0]


def keyframes_in_ecef(poses: np.ndarray, scale: np.ndarray, chain: np.ndarray) -> np.ndarray:
    """``chain [R_k | s_k t_k]`` (K, 4, 4) of SLAM-world keyframes ``poses`` (K, 4, 4)."""
    scaled = np.array(poses, dtype=np.float64, copy=True)
    scaled[:, :3, 3] *= np.asarray(scale, dtype=np.float64)[:, None]
    return chain @ scaled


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
    ``vio_poses`` (M, 4, 4); ``kf_index`` (K,) frame index of each keyframe's metric pose
    ``kf_poses`` (K, 4, 4) with VIO-to-metric ``kf_scale`` (K,). Returns ``(has (N,) bool,
    poses (has.sum(), 4, 4))``, rotations projected onto SO(3).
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
    poses = out[has]
    poses[:, :3, :3] = Rotation.from_matrix(poses[:, :3, :3]).as_matrix()
    return has, poses


def scene_frame(scene_dir: str | os.PathLike) -> dict | None:
    """The environment frame already used by the prepared 4Seasons sequences of ``scene_dir``
    (``meta.json`` key ``frame``), or None; an error if they disagree."""
    scene_dir = Path(scene_dir)
    found: dict | None = None
    where = None
    for meta_path in sorted(scene_dir.glob(f"*/{META_FILE}")):
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            continue
        frame = meta.get("frame") if isinstance(meta, dict) else None
        if meta.get("source") != "4seasons" or not isinstance(frame, dict):
            continue
        if found is None:
            found, where = frame, meta_path
        elif frame.get("enu_to_ecef") != found.get("enu_to_ecef"):
            raise ValueError(f"{meta_path}: another environment frame than {where}; prepare "
                             "every recording of an environment into one scene in one frame")
    return found


def _frame_record(reference: str, enu_to_ecef: np.ndarray) -> dict:
    return {
        "kind": "ENU",
        "reference_recording": reference,
        "origin_ecef": enu_to_ecef[:3, 3].tolist(),
        "enu_to_ecef": enu_to_ecef.tolist(),
    }


def read_recording(recording: Path, frame: dict) -> RawSequence:
    """The frames with a pose of one raw recording folder, in the environment ``frame`` (a
    :func:`_frame_record`); what was skipped is logged in one line."""
    if not recording.is_dir():
        raise FileNotFoundError(f"{recording}: not found (expected {_LAYOUT})")
    transformations = recording / "Transformations.txt"
    blocks = read_transformations(transformations)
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
    gnss_file = recording / "GNSSPoses.txt"
    kf_ts, kf_slam, kf_scale, kf_skipped = read_gnss_poses(gnss_file)
    vio_ts, vio_poses, vio_skipped = read_vio(recording / "result.txt")
    vio_index = match_frames(frames, vio_ts, MATCH_TOLERANCE_NS)
    kf_index = match_frames(frames, kf_ts, 0)
    if (kf_index < 0).any():
        log.warning("%s: %d keyframes match no frame of times.txt; ignored",
                    recording, int((kf_index < 0).sum()))
    good_kf = kf_index >= 0
    if not good_kf.any():
        raise ValueError(f"{gnss_file}: no keyframe matches a frame of times.txt")
    to_env = np.linalg.inv(np.asarray(frame["enu_to_ecef"], dtype=np.float64))
    chain = to_env @ slam_to_ecef(blocks)
    kf_env = keyframes_in_ecef(kf_slam[good_kf], kf_scale[good_kf], chain)
    good_vio = vio_index >= 0
    has, poses = chain_poses(frames, vio_index[good_vio], vio_poses[good_vio],
                             kf_index[good_kf], kf_env, kf_scale[good_kf])
    if not has.all():
        log.warning("%s: %d of %d frames have neither a GNSS nor a VIO pose; skipped",
                    recording, int((~has).sum()), len(frames))
    kept = frames[has]
    log.info("%s: %d frames with a pose (%d keyframes); skipped %d frames without a pose, "
             "%d non-finite GNSSPoses.txt rows, %d non-finite result.txt rows",
             recording, len(kept), int(good_kf.sum()), int((~has).sum()), kf_skipped, vio_skipped)
    meta = {
        TIMESTAMP_SECONDS: 1e-9,
        "camera": None,
        "raw": str(recording),
        "skipped_without_pose": int((~has).sum()),
        "skipped_non_finite_rows": {"GNSSPoses.txt": kf_skipped, "result.txt": vio_skipped},
        "keyframes": int(good_kf.sum()),
        "pose_frame": "cam0-to-world in the environment's ENU frame (metres): "
                      "inv(enu_to_ecef) T_e_gpsw inv(T_w_gpsw) T_S_AS diag(s, s, s, 1) G",
        "frame": frame,
        "transforms_used": {b: blocks[b] for b in CHAIN_BLOCKS},
        "transformations": transformations.read_text(),
    }
    return RawSequence(kept, poses, [str(cam0 / f"{ts}.png") for ts in kept.tolist()], meta)


def prepare_fourseasons(
    raw_root: str | os.PathLike,
    out_root: str | os.PathLike,
    scene: str,
    recordings: list[str] | None = None,
    image_size: int = 128,
    workers: int = 1,
    progress: bool = True,
) -> list[Path]:
    """Prepare recordings of ``raw_root`` (default: all) as ``out_root/scene/<paper name>``, all
    in the scene's one environment frame (:func:`scene_frame`, else the first recording's ENU)."""
    names = sorted(select_raw_folders(raw_root, recordings, "times.txt", "4Seasons", "recording"))
    scene_dir = Path(out_root) / scene
    frame = scene_frame(scene_dir)
    if frame is None:
        reference = Path(raw_root) / names[0]
        frame = _frame_record(names[0],
                              enu_frame(read_transformations(reference / "Transformations.txt")))
    return [
        write_sequence(scene_dir / sequence_name(name),
                       partial(read_recording, Path(raw_root) / name, frame),
                       {"source": "4seasons", "image_size": image_size}, (image_size,), workers,
                       progress)
        for name in names
    ]
