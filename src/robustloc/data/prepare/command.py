"""``robustloc-prepare``: convert a data source once into the prepared layout.

Subcommands: ``robotcar`` (raw Oxford RobotCar traversals), ``4seasons`` (raw 4Seasons
recordings), ``7scenes`` (Microsoft 7-Scenes), ``cambridge`` (Cambridge Landmarks),
``reference`` (the processed package of the public RobustLoc code), ``perturb``
(Perturbed RobotCar: corrupted copies of prepared sequences), ``synthetic`` (the built-in
synthetic world, :mod:`robustloc.data.synthetic`); ``check`` verifies a prepared copy
(:mod:`robustloc.data.prepare.check`) and exits 1 on a mismatch. Each lives in its own module
of this package and shares the resumable writers of :mod:`robustloc.data.prepare.writer`. Each
run holds its output scene's lock (:func:`~robustloc.data.layout.scene_lock`): a second
``robustloc-prepare`` on the same scene stops at once with one line.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from robustloc.options import ListAction, add_deprecated


def _root(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--root", default="data", help="prepared data root (default: data)")
    add_deprecated(parser, "--out", "--root", "root")


def _common(parser: argparse.ArgumentParser, scene_required: bool = True) -> None:
    _root(parser)
    parser.add_argument("--scene", required=scene_required, help="prepared scene name")
    parser.add_argument("--image-size", type=int, default=128,
                        help="shorter image side after resizing (default: 128)")
    parser.add_argument("--workers", type=int,
                        help="parallel worker processes (default: CPU count, at most 8)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robustloc-prepare",
        description="Convert a dataset once into the prepared layout "
        "<root>/<scene>/<sequence>/{images/<timestamp>.png, poses.txt, meta.json}. Resumable: "
        "finished sequences are checked and skipped, interrupted or damaged ones continue. "
        "One run at a time per scene.",
    )
    sub = parser.add_subparsers(dest="source", required=True, metavar="SOURCE")

    p = sub.add_parser("robotcar", help="raw Oxford RobotCar traversals (SDK format)")
    p.add_argument("raw", help="folder of traversals <date>/{stereo.timestamps,stereo/centre,gps}")
    p.add_argument("--sequences", action=ListAction,
                   help="traversal names, space- or comma-separated (default: all found)")
    p.add_argument("--models", help="SDK camera models folder: undistort the images, as the "
                   "public package was (without it the images stay distorted)")
    _common(p)

    p = sub.add_parser("4seasons", help="raw 4Seasons recordings")
    p.add_argument("raw", help="folder of recordings (each with times.txt, GNSSPoses.txt, ...)")
    p.add_argument("--recordings", action=ListAction,
                   help="recording folder names, space- or comma-separated (default: all found)")
    _common(p)

    for source, dataset, example in (("7scenes", "Microsoft 7-Scenes", "chess"),
                                     ("cambridge", "Cambridge Landmarks", "KingsCollege")):
        p = sub.add_parser(source, help=f"raw {dataset} scene folders")
        p.add_argument("--raw", required=True,
                       help=f"folder of the unzipped scene folders ({example}/, ...)")
        p.add_argument("--root", default="data", help="prepared data root (default: data)")
        p.add_argument("--scenes", action=ListAction,
                       help=f"scene folder names, e.g. {example}, space- or comma-separated "
                            "(default: all found)")
        p.add_argument("--image-size", type=int, default=128,
                       help="shorter image side after resizing (default: 128)")
        p.add_argument("--workers", type=int,
                       help="parallel worker processes (default: CPU count, at most 8)")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("reference", help="the public RobustLoc processed package")
    p.add_argument("images", help="folder of <sequence>/stereo/centre_128/<timestamp>.png")
    p.add_argument("poses", help="folder of <sequence>_tR.txt / <sequence>_tq.txt")
    p.add_argument("--sequences", action=ListAction,
                   help="sequence names, space- or comma-separated (default: all found)")
    p.add_argument("--image-folder", default="stereo/centre_128",
                   help="image folder inside each sequence (default: stereo/centre_128)")
    p.add_argument("--drop-trailing-images", action="store_true",
                   help="drop images after the last pose row instead of failing")
    _common(p)

    p = sub.add_parser("perturb", help="Perturbed RobotCar: corrupted copies of prepared sequences")
    _root(p)
    p.add_argument("--scene", default="robotcar_loop", help="source scene (default: robotcar_loop)")
    p.add_argument("--preset", choices=("medium", "hard"), default="medium")
    p.add_argument("--out-scene", help="new scene (default: <scene>_<preset>)")
    p.add_argument("--sequences", action=ListAction, required=True,
                   help="sequences to corrupt (test), space- or comma-separated")
    p.add_argument("--severity", type=int, default=3, choices=range(1, 6), metavar="1..5")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-link", action="store_true",
                   help="do not link the other sequences of the source scene into the new one")
    p.add_argument("--workers", type=int,
                   help="parallel worker processes (default: CPU count, at most 8)")
    p.add_argument("--no-progress", action="store_true")

    p = sub.add_parser("check", help="verify a prepared copy: frame counts, image size, pose "
                       "sanity, one frame per scene, training-split statistics")
    p.add_argument("--root", default="data", help="prepared data root (default: data)")
    p.add_argument("--image-size", type=int, default=128,
                   help="the shorter image side expected (default: 128)")
    p.add_argument("--compare", nargs=2, metavar=("RAW_SCENE", "REFERENCE_SCENE"),
                   help="also check that the reference package's images match the raw-prepared "
                   "frames of their own timestamps, not a neighbour's")

    sub.add_parser("synthetic", add_help=False,
                   help="the built-in synthetic world (options: robustloc-prepare synthetic -h)")
    return parser


def _scene_dir(args: argparse.Namespace) -> Path | None:
    """The one scene a source writes; None for the multi-scene sources, which lock each."""
    if args.source in ("7scenes", "cambridge"):
        return None
    if args.source == "perturb":
        return Path(args.root) / (args.out_scene or f"{args.scene}_{args.preset}")
    return Path(args.root) / args.scene


def _run(args: argparse.Namespace) -> None:
    # Imported here, after parsing: --help and argument errors answer without loading torch.
    from robustloc.data.layout import scene_lock
    from robustloc.data.prepare.writer import default_workers

    if args.workers is None:
        args.workers = default_workers()
    scene_dir = _scene_dir(args)
    if scene_dir is None:
        _prepare(args)
        return
    with scene_lock(scene_dir):
        _prepare(args)


def _prepare(args: argparse.Namespace) -> None:
    progress = not args.no_progress
    if args.source == "robotcar":
        from robustloc.data.prepare.robotcar import prepare_robotcar

        prepare_robotcar(args.raw, args.root, args.scene, args.sequences, args.image_size,
                         args.models, args.workers, progress)
    elif args.source == "4seasons":
        from robustloc.data.prepare.fourseasons import prepare_fourseasons

        prepare_fourseasons(args.raw, args.root, args.scene, args.recordings, args.image_size,
                            args.workers, progress)
    elif args.source == "7scenes":
        from robustloc.data.prepare.sevenscenes import prepare_sevenscenes

        prepare_sevenscenes(args.raw, args.root, args.scenes, args.image_size, args.workers,
                            progress)
    elif args.source == "cambridge":
        from robustloc.data.prepare.cambridge import prepare_cambridge

        prepare_cambridge(args.raw, args.root, args.scenes, args.image_size, args.workers,
                          progress)
    elif args.source == "reference":
        from robustloc.data.prepare.reference import prepare_reference

        prepare_reference(args.images, args.poses, args.root, args.scene, args.sequences,
                          args.image_size, args.image_folder, args.drop_trailing_images,
                          args.workers, progress)
    elif args.source == "perturb":
        from robustloc.data.prepare.perturb import perturb_scene

        out_scene = args.out_scene or f"{args.scene}_{args.preset}"
        perturb_scene(args.root, args.scene, out_scene, args.sequences, args.preset,
                      args.severity, args.seed, not args.no_link, args.workers, progress)


def prepare_hint(scene: str, root: str | Path) -> str:
    """The command that prepares ``root/scene``: the synthetic scenes are rendered by
    ``robustloc-prepare synthetic``; the others come from a raw download (docs/data.md)."""
    from robustloc.data.synthetic.scenes import SPLITS

    if scene in SPLITS:
        return f"render it with: robustloc-prepare synthetic --scene {scene} --root {root}"
    return (f"prepare it with robustloc-prepare <source> --root {root} ... from the raw data "
            "(docs/data.md)")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``robustloc-prepare``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["synthetic"]:
        try:
            from robustloc.data.prepare.synthetic import prepare_synthetic_cli
        except ImportError as exc:
            print(f"robustloc-prepare: error: the synthetic world is unavailable ({exc})",
                  file=sys.stderr)
            return 2
        return int(prepare_synthetic_cli(argv[1:]) or 0)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        if args.source == "check":
            from robustloc.data.prepare.check import main_check

            return main_check(args.root, args.image_size, args.compare)
        _run(args)
        where = _scene_dir(args) or Path(args.root)
        print(f"robustloc-prepare {args.source}: done; the prepared data are in {where} "
              f"(check them with: robustloc-prepare check --root {args.root})")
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
