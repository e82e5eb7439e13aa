"""``robustloc-prepare``: convert a data source once into the prepared layout.

Subcommands: ``robotcar`` (raw Oxford RobotCar traversals), ``4seasons`` (raw 4Seasons
recordings), ``reference`` (the processed package of the public RobustLoc code), ``perturb``
(Perturbed RobotCar: corrupted copies of prepared sequences), ``synthetic`` (the built-in
synthetic world, :mod:`robustloc.data.synthetic`).

Every writer here is resumable and leaves nothing half-written: images are written atomically
(a crash leaves either no file or a complete one), the options of an unfinished sequence are kept
in ``.prepare.json`` so that a resumed run cannot mix two image sizes, and ``meta.json`` is
written last, so a finished sequence (``meta.json`` exists) is skipped without being read.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from robustloc._io import atomic_write
from robustloc.data.layout import (
    IMAGE_NAME,
    IMAGES_DIR,
    POSES_FILE,
    image_path,
    is_complete,
    read_sequence,
    write_sequence_meta,
)
from robustloc.data.poses import write_prepared_poses

log = logging.getLogger("robustloc.prepare")

PROGRESS_FILE = ".prepare.json"


# ---------------------------------------------------------------- sequences


def begin_sequence(seq_dir: str | os.PathLike, options: dict[str, Any]) -> bool:
    """Prepare ``seq_dir`` for writing; False when the sequence is already complete.

    Removes leftovers of an interrupted run (temporary files, anything in ``images/`` that is
    not ``<timestamp>.png``) and records ``options``; resuming with different options is an
    error, since the images already written would not match.
    """
    seq_dir = Path(seq_dir)
    if is_complete(seq_dir):
        return False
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
    return True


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


def list_raw_folders(raw_root: str | os.PathLike, marker: str, dataset: str) -> list[str]:
    """Sorted names of the folders under ``raw_root`` that hold a file ``marker``."""
    raw_root = Path(raw_root)
    if not raw_root.is_dir():
        raise FileNotFoundError(f"{raw_root}: raw {dataset} folder not found")
    return sorted(p.name for p in raw_root.iterdir() if (p / marker).is_file())


def default_workers() -> int:
    return max(1, min(8, (os.cpu_count() or 1)))


# ---------------------------------------------------------------- command line


def _common(parser: argparse.ArgumentParser, scene_required: bool = True) -> None:
    parser.add_argument("--out", default="data", help="prepared data root (default: data)")
    parser.add_argument("--scene", required=scene_required, help="prepared scene name")
    parser.add_argument("--image-size", type=int, default=128,
                        help="shorter image side after resizing (default: 128)")
    parser.add_argument("--workers", type=int, default=default_workers(),
                        help="parallel worker processes (default: CPU count, at most 8)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robustloc-prepare",
        description="Convert a dataset once into the prepared layout "
        "<out>/<scene>/<sequence>/{images/<timestamp>.png, poses.txt, meta.json}. Resumable: "
        "finished sequences are skipped, interrupted ones continue.",
    )
    sub = parser.add_subparsers(dest="source", required=True, metavar="SOURCE")

    p = sub.add_parser("robotcar", help="raw Oxford RobotCar traversals (SDK format)")
    p.add_argument("raw", help="folder of traversals <date>/{stereo.timestamps,stereo/centre,gps}")
    p.add_argument("--sequences", nargs="+", help="traversal names (default: all found)")
    p.add_argument("--models", help="SDK camera models folder: undistort the images")
    _common(p)

    p = sub.add_parser("4seasons", help="raw 4Seasons recordings")
    p.add_argument("raw", help="folder of recordings (each with times.txt, GNSSPoses.txt, ...)")
    p.add_argument("--recordings", nargs="+", help="recording folder names (default: all found)")
    _common(p)

    p = sub.add_parser("reference", help="the public RobustLoc processed package")
    p.add_argument("images", help="folder of <sequence>/stereo/centre_128/<timestamp>.png")
    p.add_argument("poses", help="folder of <sequence>_tR.txt / <sequence>_tq.txt")
    p.add_argument("--sequences", nargs="+", help="sequence names (default: all found)")
    p.add_argument("--image-folder", default="stereo/centre_128",
                   help="image folder inside each sequence (default: stereo/centre_128)")
    p.add_argument("--drop-trailing-images", action="store_true",
                   help="drop images after the last pose row instead of failing")
    _common(p)

    p = sub.add_parser("perturb", help="Perturbed RobotCar: corrupted copies of prepared sequences")
    p.add_argument("--root", default="data", help="prepared data root (default: data)")
    p.add_argument("--scene", default="robotcar_loop", help="source scene (default: robotcar_loop)")
    p.add_argument("--preset", choices=("medium", "hard"), default="medium")
    p.add_argument("--out-scene", help="new scene (default: <scene>_<preset>)")
    p.add_argument("--sequences", nargs="+", required=True, help="sequences to corrupt (test)")
    p.add_argument("--severity", type=int, default=3, choices=range(1, 6), metavar="1..5")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-link", action="store_true",
                   help="do not link the other sequences of the source scene into the new one")
    p.add_argument("--workers", type=int, default=default_workers())
    p.add_argument("--no-progress", action="store_true")

    sub.add_parser("synthetic", add_help=False,
                   help="the built-in synthetic world (options: robustloc-prepare synthetic -h)")
    return parser


def _run(args: argparse.Namespace) -> None:
    progress = not args.no_progress
    if args.source == "robotcar":
        from robustloc.data.robotcar import prepare_robotcar

        prepare_robotcar(args.raw, args.out, args.scene, args.sequences, args.image_size,
                         args.models, args.workers, progress)
    elif args.source == "4seasons":
        from robustloc.data.fourseasons import prepare_fourseasons

        prepare_fourseasons(args.raw, args.out, args.scene, args.recordings, args.image_size,
                            args.workers, progress)
    elif args.source == "reference":
        from robustloc.data.robotcar import prepare_reference

        prepare_reference(args.images, args.poses, args.out, args.scene, args.sequences,
                          args.image_size, args.image_folder, args.drop_trailing_images,
                          args.workers, progress)
    elif args.source == "perturb":
        from robustloc.data.perturb import perturb_scene

        out_scene = args.out_scene or f"{args.scene}_{args.preset}"
        perturb_scene(args.root, args.scene, out_scene, args.sequences, args.preset,
                      args.severity, args.seed, not args.no_link, args.workers, progress)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``robustloc-prepare``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["synthetic"]:
        try:
            from robustloc.data.synthetic import prepare_synthetic_cli
        except ImportError as exc:
            print(f"robustloc-prepare: error: the synthetic world is unavailable ({exc})",
                  file=sys.stderr)
            return 2
        return int(prepare_synthetic_cli(argv[1:]) or 0)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        _run(args)
    except (OSError, ValueError) as exc:
        print(f"robustloc-prepare: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("robustloc-prepare: interrupted; run the same command again to resume",
              file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
