"""The public RobustLoc processed package (RobotCar ``stereo/centre_128`` images and
``<sequence>_tR.txt`` / ``_tq.txt`` pose files, as MapNet's pipeline wrote them) -> the prepared
layout: each sequence's sorted images, one pose row each, in order, resized as they are."""

from __future__ import annotations

import logging
import os
from functools import partial
from pathlib import Path

import numpy as np

from robustloc.data.layout import TIMESTAMP_SECONDS
from robustloc.data.poses import read_pose_file
from robustloc.data.prepare.writer import RawSequence, timestamped_pngs, write_sequence

__all__ = ["REFERENCE_IMAGES", "prepare_reference", "read_reference_sequence",
           "reference_pose_file"]

log = logging.getLogger("robustloc.prepare")

REFERENCE_IMAGES = "stereo/centre_128"


def reference_pose_file(poses_dir: str | os.PathLike, sequence: str) -> Path:
    """``<poses_dir>/<sequence>_tR.txt`` or ``_tq.txt``, whichever exists."""
    for suffix in ("_tR.txt", "_tq.txt"):
        path = Path(poses_dir) / f"{sequence}{suffix}"
        if path.is_file():
            return path
    raise FileNotFoundError(
        f"{Path(poses_dir) / sequence}_tR.txt: not found (expected {sequence}_tR.txt or "
        f"{sequence}_tq.txt in {poses_dir})"
    )


def read_reference_sequence(images_dir: Path, pose_file: Path,
                            drop_trailing_images: bool = False) -> RawSequence:
    """One sequence of the public RobustLoc package: sorted images, one pose row each, in order.

    With ``drop_trailing_images`` the images after the last pose row are dropped (the public code
    drops the last 13 images of 2014-06-23-15-41-25 this way); any other mismatch is an error.
    """
    images = timestamped_pngs(images_dir, f"the reference package's {REFERENCE_IMAGES}/"
                              "<timestamp>.png images")
    poses = read_pose_file(pose_file)
    stamps = np.array(sorted(images), dtype=np.int64)
    if len(stamps) != len(poses):
        if drop_trailing_images and len(stamps) > len(poses):
            log.warning("%s: %d trailing images without a pose row dropped",
                        images_dir, len(stamps) - len(poses))
            stamps = stamps[: len(poses)]
        else:
            extra = len(stamps) > len(poses)
            hint = " (use --drop-trailing-images to drop the extra ones)" if extra else ""
            raise ValueError(f"{pose_file}: {len(poses)} pose rows but {images_dir} holds "
                             f"{len(stamps)} images; expected one row per image{hint}")
    meta = {
        TIMESTAMP_SECONDS: 1e-6,
        "camera": None,
        "raw": str(images_dir),
        "pose_file": str(pose_file),
        "pose_frame": "as distributed: vehicle-to-world, t = UTM (northing, easting, altitude)",
    }
    return RawSequence(stamps, poses, [str(images[ts]) for ts in stamps.tolist()], meta)


def prepare_reference(
    images_root: str | os.PathLike,
    poses_dir: str | os.PathLike,
    out_root: str | os.PathLike,
    scene: str,
    sequences: list[str] | None = None,
    image_size: int = 128,
    image_folder: str = REFERENCE_IMAGES,
    drop_trailing_images: bool = False,
    workers: int = 1,
    progress: bool = True,
) -> list[Path]:
    """Prepare sequences (default: all with an image folder) of the reference package."""
    images_root = Path(images_root)
    if not images_root.is_dir():
        raise FileNotFoundError(f"{images_root}: reference package folder not found")
    names = sequences or sorted(p.name for p in images_root.iterdir()
                                if (p / image_folder).is_dir())
    if not names:
        raise FileNotFoundError(f"{images_root}: no <sequence>/{image_folder} folder found")
    return [
        write_sequence(Path(out_root) / scene / name,
                       partial(read_reference_sequence, images_root / name / image_folder,
                               reference_pose_file(poses_dir, name), drop_trailing_images),
                       {"source": "reference", "image_size": image_size}, (image_size,),
                       workers, progress)
        for name in names
    ]
