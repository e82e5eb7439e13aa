"""The writers' toolkit shared by every ``robustloc-prepare`` source.

Every writer is resumable and leaves nothing half-written: images are written atomically
(a crash leaves either no file or a complete one), the options of an unfinished sequence are kept
in ``.prepare.json`` so that a resumed run cannot mix two image sizes, and ``meta.json`` is
written last. A finished sequence (``meta.json`` exists) is checked on every run
(:func:`is_finished`: one image per pose, each of the recorded size) and skipped when whole;
one that is not whole is resumed like an interrupted one, keeping its good images.

:func:`write_sequence` is the one per-sequence scaffold of every source: skip a finished
sequence, read the raw one (the source's own :class:`RawSequence` reader), convert its images in
parallel, write ``poses.txt`` and ``meta.json``.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image
from tqdm import tqdm

from robustloc.atomic import atomic_write
from robustloc.data.images import copy_resized
from robustloc.data.layout import (
    IMAGE_NAME,
    IMAGES_DIR,
    META_FILE,
    POSES_FILE,
    image_path,
    is_complete,
    read_sequence,
    sequence_defect,
    write_sequence_meta,
)
from robustloc.data.poses import read_prepared_poses, write_prepared_poses

PROGRESS_FILE = ".prepare.json"
log = logging.getLogger("robustloc.prepare")


# ---------------------------------------------------------------- sequences


def is_finished(seq_dir: str | os.PathLike) -> bool:
    """Whether ``seq_dir`` is a finished, whole sequence. A finished one that is not whole
    (:func:`~robustloc.data.layout.sequence_defect`) is turned back into an interrupted one: its
    images of the wrong size or without a pose are removed, then its ``meta.json``."""
    seq_dir = Path(seq_dir)
    if not is_complete(seq_dir):
        return False
    defect = sequence_defect(seq_dir)
    if defect is None:
        return True
    log.warning("%s: %s; preparing what is missing", seq_dir, defect)
    try:
        size = list(json.loads((seq_dir / META_FILE).read_text())["image_size"])
        listed = {image_path(seq_dir, ts).name
                  for ts in read_prepared_poses(seq_dir / POSES_FILE)[0]}
    except (OSError, ValueError, KeyError, TypeError):
        size, listed = [], set()
    images = seq_dir / IMAGES_DIR
    for p in images.iterdir() if images.is_dir() else ():
        if p.name in listed:
            try:
                with Image.open(p) as img:
                    if [img.height, img.width] == size:
                        continue
            except OSError:
                pass
        if p.is_file():
            p.unlink()
    (seq_dir / META_FILE).unlink()
    return False


def begin_sequence(seq_dir: str | os.PathLike, options: dict[str, Any]) -> None:
    """Prepare ``seq_dir``, an unfinished sequence, for writing.

    Removes leftovers of an interrupted run (temporary files, anything in ``images/`` that is
    not ``<timestamp>.png``) and records ``options``; resuming with different options is an
    error, since the images already written would not match.
    """
    seq_dir = Path(seq_dir)
    images = seq_dir / IMAGES_DIR
    images.mkdir(parents=True, exist_ok=True)
    for folder in (seq_dir, images):
        for p in folder.iterdir():
            if p.is_file() and p.name.startswith(".") and ".tmp" in p.name:
                p.unlink()
    for p in images.iterdir():
        if p.is_file() and not IMAGE_NAME.match(p.name):
            p.unlink()
    record = seq_dir / PROGRESS_FILE
    wanted = json.loads(json.dumps(options))
    if record.is_file():
        try:
            previous = json.loads(record.read_text())
        except json.JSONDecodeError:
            previous = None
        if previous is not None and previous != wanted:
            raise ValueError(
                f"{record}: an unfinished run used other options ({previous}), not {wanted}; "
                f"remove {seq_dir} to start again"
            )
    atomic_write(record, json.dumps(wanted, indent=2, sort_keys=True) + "\n")


def finish_sequence(
    seq_dir: str | os.PathLike,
    timestamps: np.ndarray,
    poses: np.ndarray,
    meta: dict[str, Any],
) -> None:
    """Write ``poses.txt``, drop images without a pose, write ``meta.json`` last, and re-read."""
    seq_dir = Path(seq_dir)
    if len(timestamps) == 0:
        raise ValueError(f"{seq_dir}: no image with a pose to write")
    keep = {image_path(seq_dir, ts).name for ts in timestamps}
    for p in (seq_dir / IMAGES_DIR).iterdir():
        if p.name not in keep:
            p.unlink()
    write_prepared_poses(seq_dir / POSES_FILE, timestamps, poses)
    write_sequence_meta(seq_dir, meta)
    (seq_dir / PROGRESS_FILE).unlink(missing_ok=True)
    read_sequence(seq_dir)


def common_image_size(seq_dir: Path, sizes: Iterable[tuple[int, int]]) -> list[int]:
    """The one (H, W) shared by all written images, as ``[H, W]``; error if they differ."""
    unique = sorted(set(sizes))
    if len(unique) != 1:
        raise ValueError(f"{seq_dir}: images of different sizes {unique[:4]}, expected one size")
    return list(unique[0])


def _image_size(seq_dir: Path, sizes: list[tuple[int, int]]) -> dict[str, Any]:
    return {"image_size": common_image_size(seq_dir, sizes)}


@dataclass(frozen=True)
class RawSequence:
    """One raw sequence as its source read it, the frames in the order written.

    ``timestamps`` (N,) int64 and ``poses`` (N, 4, 4) float64 (in the source's frame convention)
    of the frames that have a pose; ``sources`` (N,) what the converter reads for each frame (the
    raw image's path); ``meta`` what ``meta.json`` records of the source; ``describe(seq_dir,
    results)`` what it records of the converted images (default: their one ``image_size``, the
    converter returning each image's (H, W)).
    """

    timestamps: np.ndarray
    poses: np.ndarray
    sources: Sequence[Any]
    meta: dict[str, Any]
    describe: Callable[[Path, list[Any]], dict[str, Any]] = _image_size


def write_sequence(
    seq_dir: str | os.PathLike,
    read: Callable[[], RawSequence],
    options: dict[str, Any],
    args: tuple = (),
    workers: int = 1,
    progress: bool = True,
    convert: Callable[[tuple], Any] = copy_resized,
    initializer: Callable[..., None] | None = None,
    initargs: tuple = (),
) -> Path:
    """Prepare one sequence into ``seq_dir`` (resumable) and return ``seq_dir``.

    A finished, whole sequence (:func:`is_finished`) is skipped before anything raw is read;
    else ``read()`` the raw sequence, :func:`begin_sequence` with ``options`` (its ``source`` is
    also ``meta.json``'s), write each frame's image by ``convert((source, dst, *args))`` over
    ``workers`` processes (:func:`run_parallel`; ``copy_resized`` by default, ``args`` then
    ``(image_size,)``), and :func:`finish_sequence`.
    """
    seq_dir = Path(seq_dir)
    if is_finished(seq_dir):
        log.info("%s: already prepared, skipped", seq_dir)
        return seq_dir
    raw = read()
    begin_sequence(seq_dir, options)
    tasks = [(source, str(image_path(seq_dir, ts)), *args)
             for ts, source in zip(raw.timestamps.tolist(), raw.sources, strict=True)]
    results = run_parallel(convert, tasks, workers, desc=seq_dir.name, progress=progress,
                           initializer=initializer, initargs=initargs)
    meta = {**raw.meta, "source": options["source"], **raw.describe(seq_dir, results)}
    finish_sequence(seq_dir, raw.timestamps, raw.poses, meta)
    return seq_dir


# ---------------------------------------------------------------- parallel jobs


def run_parallel(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    workers: int = 1,
    desc: str = "",
    progress: bool = True,
    initializer: Callable[..., None] | None = None,
    initargs: tuple = (),
) -> list[Any]:
    """``[fn(t) for t in tasks]`` over ``workers`` processes, in order, with a progress bar.

    ``fn`` and ``initializer`` must be module-level functions (they are pickled). The first
    failure cancels the tasks not yet started and is raised; what finished stays finished.
    """
    bar = tqdm(total=len(tasks), desc=desc, unit="img", disable=not progress, leave=False)
    try:
        if workers <= 1 or len(tasks) <= 1:
            if initializer is not None:
                initializer(*initargs)
            results = []
            for task in tasks:
                results.append(fn(task))
                bar.update()
            return results
        with ProcessPoolExecutor(workers, initializer=initializer, initargs=initargs) as pool:
            futures = [pool.submit(fn, task) for task in tasks]
            for future in futures:
                future.add_done_callback(lambda _: bar.update())
            wait(futures, return_when=FIRST_EXCEPTION)
            for future in futures:
                if future.done() and future.exception() is not None:
                    for other in futures:
                        other.cancel()
                    raise future.exception()
            return [future.result() for future in futures]
    finally:
        bar.close()


def timestamped_pngs(folder: Path, layout: str) -> dict[int, Path]:
    """``{timestamp: path}`` of the ``<timestamp>.png`` images in ``folder`` (other files are
    ignored); ``FileNotFoundError`` naming ``layout`` (what was expected) without the folder,
    ``ValueError`` naming a PNG whose name is not a timestamp."""
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: not found (expected {layout})")
    images = {}
    for p in folder.iterdir():
        if p.suffix.lower() != ".png":
            continue
        if not p.stem.isdigit():
            raise ValueError(f"{p}: expected images named <timestamp>.png")
        images[int(p.stem)] = p
    return images


def list_raw_folders(raw_root: str | os.PathLike, marker: str, dataset: str) -> list[str]:
    """Sorted names of the folders under ``raw_root`` that hold a file ``marker``."""
    raw_root = Path(raw_root)
    if not raw_root.is_dir():
        raise FileNotFoundError(f"{raw_root}: raw {dataset} folder not found")
    return sorted(p.name for p in raw_root.iterdir() if (p / marker).is_file())


def select_raw_folders(raw_root: str | os.PathLike, requested: Sequence[str] | None,
                       marker: str, dataset: str, what: str, expected: str | None = None,
                       known_only: bool = False) -> list[str]:
    """The folders of ``raw_root`` to prepare: ``requested``, else every one that holds a file
    ``marker`` (:func:`list_raw_folders`). ``FileNotFoundError`` where there is none and, with
    ``known_only``, for a requested folder that holds no ``marker``; the messages call a folder
    a ``what`` (``"scene"``, ``"traversal"``) of ``dataset`` and name the ``expected`` layout."""
    found = list_raw_folders(raw_root, marker, dataset) if known_only or not requested else []
    names = list(requested or found)
    if not names:
        hint = f"(expected {expected})" if expected else "found"
        raise FileNotFoundError(f"{raw_root}: no {what} folder with {marker} {hint}")
    unknown = [name for name in names if known_only and name not in found]
    if unknown:
        raise FileNotFoundError(
            f"{Path(raw_root) / unknown[0]}: not a {dataset} {what} folder with {marker} "
            f"(found: {', '.join(found) or 'none'})")
    return names


def default_workers() -> int:
    return max(1, min(8, (os.cpu_count() or 1)))
