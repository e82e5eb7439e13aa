"""Frame sources for streaming: a folder of images in order, or the frames of a video file.

Each yields ``(timestamp, image)`` with ``image`` uint8 ``(3, H, W)`` RGB, one frame at a time
(a video is decoded as it is read, never loaded whole).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from pathlib import Path

import cv2
import torch

from robustloc.data.images import read_frame
from robustloc.data.layout import IMAGES_DIR, META_FILE, seconds_per_timestamp

__all__ = ["IMAGE_SUFFIXES", "iter_frames", "iter_image_folder", "iter_video", "list_images"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")


def _natural_key(name: str) -> list:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def list_images(folder: str | os.PathLike) -> tuple[list[Path], list[int]]:
    """The images of ``folder`` in order, with their timestamps.

    When every file stem is an integer (the prepared layout's ``<timestamp>.png``), images are
    ordered by it and it is their timestamp; otherwise they are in natural name order
    (``frame2`` before ``frame10``) and the timestamp is the position.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: image folder not found")
    paths = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
    if not paths:
        raise ValueError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) found")
    if all(p.stem.isdigit() for p in paths):
        paths.sort(key=lambda p: int(p.stem))
        return paths, [int(p.stem) for p in paths]
    paths.sort(key=lambda p: _natural_key(p.name))
    return paths, list(range(len(paths)))


def iter_image_folder(folder: str | os.PathLike) -> Iterator[tuple[int, torch.Tensor]]:
    """``(timestamp, uint8 (3, H, W))`` for each image of ``folder`` (see :func:`list_images`)."""
    paths, timestamps = list_images(folder)
    for path, timestamp in zip(paths, timestamps, strict=True):
        yield timestamp, read_frame(path)


def iter_video(path: str | os.PathLike) -> Iterator[tuple[float, torch.Tensor]]:
    """``(time in seconds, uint8 (3, H, W) RGB)`` for each frame of a video, decoded by OpenCV.

    The time is ``frame index / fps`` (the container's frame rate), or the index when the video
    declares no frame rate.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: video file not found")
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise ValueError(f"{path}: OpenCV cannot open this file as a video")
    try:
        fps = capture.get(cv2.CAP_PROP_FPS)
        index = 0
        while True:
            ok, bgr = capture.read()
            if not ok:
                break
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            yield (index / fps if fps > 0 else float(index)), torch.from_numpy(rgb).permute(2, 0, 1)
            index += 1
    finally:
        capture.release()
    if index == 0:
        raise ValueError(f"{path}: no frame could be decoded")


def timestamp_seconds(source: str | os.PathLike) -> float | None:
    """Seconds per unit of the timestamps that :func:`iter_frames` gives for ``source``: 1 for a
    video; for the ``images/`` folder of a prepared sequence, its ``meta.json``'s unit; None (the
    numbers as they are) for any other folder, whose file names carry no unit."""
    source = Path(source)
    if source.is_file():
        return 1.0
    meta = source.parent / META_FILE
    if source.name == IMAGES_DIR and meta.is_file():
        try:
            return seconds_per_timestamp(json.loads(meta.read_text()))
        except (ValueError, AttributeError):
            raise ValueError(f"{meta}: not a JSON object of sequence metadata") from None
    return None


def iter_frames(source: str | os.PathLike) -> Iterator[tuple[int | float, torch.Tensor]]:
    """Frames of ``source``: a folder of images, or a video file."""
    source = Path(source)
    if source.is_dir():
        return iter_image_folder(source)
    if source.is_file():
        return iter_video(source)
    raise FileNotFoundError(f"{source}: neither an image folder nor a video file")
