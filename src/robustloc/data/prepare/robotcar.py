"""Oxford RobotCar: raw SDK-format traversals -> the prepared layout.

Raw traversal folder (as downloaded)::

    <traversal>/stereo.timestamps        "<unix µs> <chunk>" per line
    <traversal>/stereo/centre/<ts>.png   raw Bayer mosaic, pattern gbrg, 8 bit
    <traversal>/gps/ins.csv              INS solution, header below

Images are demosaiced with bilinear interpolation as the SDK does (``colour-demosaicing``),
optionally undistorted with the SDK's camera model (``stereo_narrow_left.txt`` and
``stereo_narrow_left_distortion_lut.bin`` in a models folder), and resized on the shorter side
as the public pipeline does: torchvision's ``Resize(size)`` (MapNet's
``scripts/process_robotcar_images.py``, whose output the public RobustLoc package holds), which
truncates the longer side, so a 960 x 1280 frame becomes 128 x 170. Intrinsics in ``meta.json``
are scaled by each axis' own ratio.

Poses are the INS solution (rows with ``INS_SOLUTION_GOOD`` only) interpolated at every image
timestamp: SLERP for the rotation, linear for the translation, with true division and without
touching the caller's timestamp list (the SDK's ``interpolate_poses`` inserts into it and floor
divides; see DESIGN §5). ``t = (northing, easting, altitude)`` in absolute UTM metres and
``R = Rz(yaw) Ry(pitch) Rx(roll)``: the INS (vehicle) frame to world, the convention of the
trajectories distributed with the public RobustLoc code. An image at most
:data:`EXTRAPOLATE_US` (25 ms, just over one 50 Hz INS period) outside the INS time range is
kept with an extrapolated pose (:func:`extrapolate_poses`): the first image of
2014-06-26-08-53-56 lies 12.2 ms before its first good INS row, and the SDK fork that MapNet,
AtLoc and RobustLoc use gives it a pose (row 0 of the authors' trajectory file). An image further
out has no pose: it is reported and skipped.
"""

from __future__ import annotations

import csv
import logging
import os
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import cv2
import numpy as np
import torchvision.transforms.v2.functional as TF
from colour_demosaicing import demosaicing_CFA_Bayer_bilinear
from PIL import Image
from scipy.spatial.transform import Rotation, Slerp

from robustloc.data.images import png_size, read_png, save_png
from robustloc.data.layout import TIMESTAMP_SECONDS
from robustloc.data.prepare.writer import (
    RawSequence,
    common_image_size,
    select_raw_folders,
    timestamped_pngs,
    write_sequence,
)
from robustloc.textfiles import read_lines

log = logging.getLogger("robustloc.prepare")

BAYER_PATTERN = "gbrg"
INS_GOOD = "INS_SOLUTION_GOOD"
INS_COLUMNS = ("timestamp", "ins_status", "northing", "easting", "altitude", "roll", "pitch", "yaw")
CENTRE_MODEL = "stereo_narrow_left"
EXTRAPOLATE_US = 25_000
"""How far (µs) outside the INS time range an image still gets an (extrapolated) pose."""
_LAYOUT = "a RobotCar traversal with stereo.timestamps, stereo/centre/ and gps/ins.csv"


# ---------------------------------------------------------------- raw files


def read_stereo_timestamps(path: str | os.PathLike) -> np.ndarray:
    """Image timestamps (N,) int64 (µs) of a ``stereo.timestamps`` file, in file order."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (expected {_LAYOUT})")
    stamps = []
    for lineno, line in enumerate(read_lines(path), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 2 or not all(p.lstrip("-").isdigit() for p in parts):
            raise ValueError(f"{path}:{lineno}: expected '<unix µs> <chunk>', got {line!r}")
        stamps.append(int(parts[0]))
    if not stamps:
        raise ValueError(f"{path}: no timestamps (expected '<unix µs> <chunk>' per line)")
    stamps = np.asarray(stamps, dtype=np.int64)
    if np.any(np.diff(stamps) <= 0):
        raise ValueError(f"{path}: timestamps must be strictly increasing")
    return stamps


def read_ins(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """The ``INS_SOLUTION_GOOD`` rows of ``gps/ins.csv``.

    Returns timestamps (M,) int64 (µs) and (M, 6) float64 columns
    ``northing, easting, altitude, roll, pitch, yaw`` (metres, radians).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (expected {_LAYOUT})")
    stamps, values = [], []
    reader = csv.reader(read_lines(path))
    header = [h.strip() for h in next(reader, [])]
    missing = [c for c in INS_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"{path}: header lacks columns {missing} (expected RobotCar ins.csv)")
    col = {name: header.index(name) for name in INS_COLUMNS}
    for lineno, row in enumerate(reader, 2):
        if not row:
            continue
        try:
            if row[col["ins_status"]].strip() != INS_GOOD:
                continue
            stamps.append(int(row[col["timestamp"]]))
            values.append([float(row[col[c]]) for c in INS_COLUMNS[2:]])
        except (IndexError, ValueError):
            raise ValueError(
                f"{path}:{lineno}: expected {len(header)} comma-separated values "
                f"(integer timestamp, numbers), got {','.join(row)[:80]!r}"
            ) from None
    if not stamps:
        raise ValueError(f"{path}: no row with ins_status {INS_GOOD}")
    stamps = np.asarray(stamps, dtype=np.int64)
    if np.any(np.diff(stamps) <= 0):
        raise ValueError(f"{path}: {INS_GOOD} timestamps must be strictly increasing")
    values = np.asarray(values, dtype=np.float64)
    if not np.isfinite(values).all():
        raise ValueError(f"{path}: non-finite values in the {INS_GOOD} rows")
    return stamps, values


def ins_to_poses(values: np.ndarray) -> np.ndarray:
    """(M, 6) ``northing, easting, altitude, roll, pitch, yaw`` -> (M, 4, 4) vehicle-to-world.

    ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (scipy's intrinsic ``"ZYX"`` with angles yaw, pitch, roll).
    """
    values = np.asarray(values, dtype=np.float64)
    poses = np.tile(np.eye(4), (len(values), 1, 1))
    poses[:, :3, :3] = Rotation.from_euler("ZYX", values[:, [5, 4, 3]]).as_matrix()
    poses[:, :3, 3] = values[:, :3]
    return poses


def interpolate_poses(
    pose_timestamps: np.ndarray, poses: np.ndarray, query_timestamps: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Poses at ``query_timestamps`` (K,): SLERP rotation, linear translation.

    ``pose_timestamps`` (M,) strictly increasing int64, ``poses`` (M, 4, 4). Returns
    ``(inside (K,) bool, poses (inside.sum(), 4, 4))``: a query outside
    ``[pose_timestamps[0], pose_timestamps[-1]]`` gets no pose (never an extrapolated or NaN one).
    Neither input is modified.
    """
    src = np.asarray(pose_timestamps, dtype=np.int64)
    query = np.array(query_timestamps, dtype=np.int64, copy=True)
    poses = np.asarray(poses, dtype=np.float64)
    if len(src) != len(poses):
        raise ValueError(f"interpolate_poses: {len(src)} timestamps but {len(poses)} poses")
    inside = (query >= src[0]) & (query <= src[-1])
    # Relative times in float64 are exact for integer microseconds below 2**53.
    t_src = (src - src[0]).astype(np.float64)
    t_query = (query[inside] - src[0]).astype(np.float64)
    out = np.tile(np.eye(4), (len(t_query), 1, 1))
    if len(t_query) == 0:
        return inside, out
    if len(src) == 1:
        out[:] = poses[0]
        return inside, out
    out[:, :3, :3] = Slerp(t_src, Rotation.from_matrix(poses[:, :3, :3]))(t_query).as_matrix()
    for axis in range(3):
        out[:, axis, 3] = np.interp(t_query, t_src, poses[:, axis, 3])
    return inside, out


def _slerp_sdk(q0: np.ndarray, q1: np.ndarray, fraction: float) -> np.ndarray:
    """The SDK's quaternion interpolation of unit ``q0``, ``q1`` (4,) at any ``fraction``
    (beyond [0, 1] it continues along the same great circle)."""
    d = float(q0 @ q1)
    if d >= 1.0:
        return (1.0 - fraction) * q0 + fraction * q1
    theta = np.arccos(min(abs(d), 1.0))
    w0 = np.sin((1.0 - fraction) * theta) / np.sin(theta)
    w1 = np.sin(fraction * theta) / np.sin(theta)
    return w0 * q0 + (-w1 if d < 0 else w1) * q1


def _pose_between(lower: np.ndarray, upper: np.ndarray, fraction: float) -> np.ndarray:
    q = _slerp_sdk(Rotation.from_matrix(lower[:3, :3]).as_quat(),
                   Rotation.from_matrix(upper[:3, :3]).as_quat(), fraction)
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(q).as_matrix()
    out[:3, 3] = (1.0 - fraction) * lower[:3, 3] + fraction * upper[:3, 3]
    return out


def extrapolate_poses(
    pose_timestamps: np.ndarray,
    poses: np.ndarray,
    query_timestamps: np.ndarray,
    tolerance: int = EXTRAPOLATE_US,
) -> tuple[np.ndarray, np.ndarray]:
    """Poses (K, 4, 4) of the queries (K,) up to ``tolerance`` outside the range of
    ``pose_timestamps`` (M,) (at least 2 poses); returns ``(kept (K,) bool, poses (kept.sum(),
    4, 4))``, the queries inside the range not kept here (:func:`interpolate_poses` has them).

    Before the range, the SDK fork's value: its ``interpolate_ins_poses`` reads the INS rows up to
    the first at or after the last query (row ``L``), and for a query ``t < t_0`` its
    ``bisect`` yields the pair (row ``L``, row ``0``) with the fraction
    ``f = (t - t_L) / (t_0 - t_L)``, slightly above 1: the pose continues from row 0 away from
    row ``L`` by ``(t_0 - t) / (t_L - t_0)`` of the way between them. After the range the fork
    divides by zero (NaN); here the last INS step is continued instead.
    """
    src = np.asarray(pose_timestamps, dtype=np.int64)
    query = np.asarray(query_timestamps, dtype=np.int64)
    poses = np.asarray(poses, dtype=np.float64)
    before = (query < src[0]) & (query >= src[0] - tolerance)
    after = (query > src[-1]) & (query <= src[-1] + tolerance)
    last = min(int(np.searchsorted(src, query.max(), side="left")), len(src) - 1)
    out = []
    for t, is_before in zip(query[before | after].tolist(), before[before | after].tolist(),
                            strict=True):
        if is_before:
            lower, upper = last, 0
        else:
            lower, upper = len(src) - 2, len(src) - 1
        fraction = (t - src[lower]) / (src[upper] - src[lower])
        out.append(_pose_between(poses[lower], poses[upper], fraction))
    return before | after, np.array(out).reshape(-1, 4, 4)


def poses_at_images(
    pose_timestamps: np.ndarray, poses: np.ndarray, query_timestamps: np.ndarray,
    tolerance: int = EXTRAPOLATE_US,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses at the image timestamps: interpolated inside the INS range, extrapolated within
    ``tolerance`` of it. Returns ``(has (K,) bool, extrapolated (K,) bool, poses (has.sum(), 4,
    4))``."""
    inside, interpolated = interpolate_poses(pose_timestamps, poses, query_timestamps)
    query = np.asarray(query_timestamps, dtype=np.int64)
    near = np.zeros(len(query), dtype=bool)
    out = np.zeros((len(query), 4, 4))
    out[inside] = interpolated
    if len(pose_timestamps) >= 2:
        near, extrapolated = extrapolate_poses(pose_timestamps, poses, query, tolerance)
        out[near] = extrapolated
    has = inside | near
    return has, near, out[has]


def resize_like_torchvision(rgb: np.ndarray, size: int) -> np.ndarray:
    """torchvision's ``Resize(size)`` of uint8 (H, W, 3): the shorter side to ``size``, the
    longer one ``int(size * long / short)`` (truncated), PIL bilinear."""
    return np.asarray(TF.resize(Image.fromarray(rgb), [size]))


def demosaic(raw: np.ndarray, pattern: str = BAYER_PATTERN) -> np.ndarray:
    """Bilinear demosaicing of a Bayer mosaic (H, W) uint8 -> RGB (H, W, 3) uint8, as the SDK."""
    if raw.ndim != 2:
        raise ValueError(f"demosaic: expected a single-channel Bayer mosaic, got shape {raw.shape}")
    rgb = demosaicing_CFA_Bayer_bilinear(raw.astype(np.float64), pattern.upper())
    return np.clip(np.round(rgb), 0, 255).astype(np.uint8)


@dataclass
class CameraModel:
    """An SDK camera model: pinhole intrinsics (pixels) and the undistortion look-up table.

    ``lut`` (H*W, 2) float64 holds, for every pixel of the undistorted image in row-major order,
    the (x, y) position in the distorted image to sample (the SDK's ``*_distortion_lut.bin``).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    lut: np.ndarray

    @classmethod
    def load(cls, models_dir: str | os.PathLike, name: str = CENTRE_MODEL) -> CameraModel:
        models_dir = Path(models_dir)
        intrinsics = models_dir / f"{name}.txt"
        lut_path = models_dir / f"{name}_distortion_lut.bin"
        for p in (intrinsics, lut_path):
            if not p.is_file():
                raise FileNotFoundError(
                    f"{p}: not found (expected the SDK camera models folder with {name}.txt "
                    f"and {name}_distortion_lut.bin)"
                )
        try:
            first = open(intrinsics).readline().split()
            fx, fy, cx, cy = (float(v) for v in first[:4])
        except ValueError:
            raise ValueError(f"{intrinsics}: first line must be 'fx fy cx cy'") from None
        lut = np.fromfile(lut_path, dtype=np.float64)
        if lut.size == 0 or lut.size % 2:
            raise ValueError(f"{lut_path}: expected 2 x H*W float64 values, got {lut.size}")
        return cls(fx, fy, cx, cy, lut.reshape(2, -1).T)

    def undistort(self, rgb: np.ndarray) -> np.ndarray:
        """Undistort a demosaiced (H, W, 3) uint8 image (bilinear sampling of the LUT)."""
        height, width = rgb.shape[:2]
        if height * width != len(self.lut):
            raise ValueError(
                f"camera model: LUT covers {len(self.lut)} pixels, image has {height}x{width}"
            )
        map_x = self.lut[:, 0].reshape(height, width).astype(np.float32)
        map_y = self.lut[:, 1].reshape(height, width).astype(np.float32)
        return cv2.remap(rgb, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def load_raw_image(path: str | os.PathLike, model: CameraModel | None = None) -> np.ndarray:
    """A raw stereo image: demosaiced and, given a camera model, undistorted. uint8 (H, W, 3)."""
    raw = read_png(path, mode=None)
    if raw.ndim != 2 or raw.dtype != np.uint8:
        raise ValueError(f"{path}: expected an 8-bit single-channel Bayer mosaic, got "
                         f"{raw.dtype} {raw.shape}")
    rgb = demosaic(raw)
    if model is None:
        return rgb
    try:
        return model.undistort(rgb)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


# ---------------------------------------------------------------- preparation

_CAMERA: CameraModel | None = None


def _init_worker(models_dir: str | None) -> None:
    global _CAMERA
    _CAMERA = CameraModel.load(models_dir) if models_dir else None


def _prepare_image(task: tuple[str, str, int]) -> tuple[int, int, int, int]:
    """Write one prepared image; returns (raw H, raw W, out H, out W)."""
    raw_path, out_path, size = task
    done = png_size(out_path)
    if done is not None:
        with Image.open(raw_path) as img:
            raw_w, raw_h = img.size
        return raw_h, raw_w, *done
    rgb = load_raw_image(raw_path, _CAMERA)
    out = resize_like_torchvision(rgb, size)
    save_png(out_path, out)
    return rgb.shape[0], rgb.shape[1], out.shape[0], out.shape[1]


def read_traversal(traversal: Path, models_dir: str | os.PathLike | None = None) -> RawSequence:
    """The images with a pose of one raw traversal folder (:func:`poses_at_images`); what has
    no pose is logged and skipped. Its ``describe`` records the raw and the written image size
    and, with the camera model of ``models_dir``, the intrinsics scaled to the written size."""
    if not traversal.is_dir():
        raise FileNotFoundError(f"{traversal}: not found (expected {_LAYOUT})")
    stamps_file = traversal / "stereo.timestamps"
    stamps = read_stereo_timestamps(stamps_file)
    images = timestamped_pngs(traversal / "stereo" / "centre", _LAYOUT)
    listed = set(stamps.tolist())
    unlisted = sorted(set(images) - listed)
    missing = sorted(listed - set(images))
    if unlisted or missing:
        example = f"{missing[0]}.png missing" if missing else f"{unlisted[0]}.png not listed"
        raise ValueError(
            f"{stamps_file}: lists {len(listed)} images but {traversal / 'stereo' / 'centre'} "
            f"holds {len(images)} ({example}); expected the same set"
        )
    ins_ts, ins_values = read_ins(traversal / "gps" / "ins.csv")
    inside, extrapolated, poses = poses_at_images(ins_ts, ins_to_poses(ins_values), stamps)
    if extrapolated.any():
        log.info("%s: %d images within %d ms of the INS time range kept with extrapolated "
                 "poses: %s", traversal, int(extrapolated.sum()), EXTRAPOLATE_US // 1000,
                 ", ".join(str(t) for t in stamps[extrapolated]))
    if not inside.all():
        log.warning(
            "%s: %d of %d images outside the INS time range [%d, %d] have no pose; skipped",
            traversal, int((~inside).sum()), len(stamps), ins_ts[0], ins_ts[-1],
        )
    if not inside.any():
        raise ValueError(f"{traversal}: no image timestamp inside the INS time range")
    camera = CameraModel.load(models_dir) if models_dir is not None else None

    def describe(seq_dir: Path, shapes: list[tuple[int, int, int, int]]) -> dict:
        out_size = common_image_size(seq_dir, (s[2:] for s in shapes))
        raw_h, raw_w = shapes[0][:2]
        camera_meta = None
        if camera is not None:
            sy, sx = out_size[0] / raw_h, out_size[1] / raw_w
            camera_meta = {"fx": camera.fx * sx, "fy": camera.fy * sy,
                           "cx": camera.cx * sx, "cy": camera.cy * sy}
        return {"image_size": out_size, "camera": camera_meta, "raw_image_size": [raw_h, raw_w]}

    kept = stamps[inside]
    meta = {
        TIMESTAMP_SECONDS: 1e-6,
        "raw": str(traversal),
        "undistorted": camera is not None,
        "bayer_pattern": BAYER_PATTERN,
        "skipped_outside_ins": int((~inside).sum()),
        "extrapolated": stamps[extrapolated].tolist(),
        "pose_frame": "INS vehicle-to-world; t = UTM (northing, easting, altitude) m; "
        "R = Rz(yaw) Ry(pitch) Rx(roll)",
    }
    return RawSequence(kept, poses, [str(images[ts]) for ts in kept.tolist()], meta, describe)


def prepare_robotcar(
    raw_root: str | os.PathLike,
    out_root: str | os.PathLike,
    scene: str,
    sequences: list[str] | None = None,
    image_size: int = 128,
    models_dir: str | os.PathLike | None = None,
    workers: int = 1,
    progress: bool = True,
) -> list[Path]:
    """Prepare the traversals ``sequences`` (default: all) of ``raw_root`` as ``out_root/scene``."""
    names = select_raw_folders(raw_root, sequences, "stereo.timestamps", "RobotCar", "traversal")
    options = {"source": "robotcar", "image_size": image_size, "undistort": models_dir is not None}
    return [
        write_sequence(Path(out_root) / scene / name,
                       partial(read_traversal, Path(raw_root) / name, models_dir), options,
                       (image_size,), workers, progress, convert=_prepare_image,
                       initializer=_init_worker,
                       initargs=(str(models_dir) if models_dir else None,))
        for name in names
    ]
