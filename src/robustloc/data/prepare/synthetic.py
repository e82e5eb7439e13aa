"""``robustloc-prepare synthetic ...``: render the built-in synthetic world."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from robustloc.data.synthetic.scenes import SPLITS
from robustloc.options import ListAction

PROG = "robustloc-prepare synthetic"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Render the built-in synthetic driving world into the prepared layout "
        "(<root>/<scene>/<sequence>/images, poses.txt, meta.json). Cached: finished sequences "
        "are kept; interrupted ones resume.",
    )
    p.add_argument("--root", default="data", help="output root (default: data)")
    p.add_argument("--scene", action="append",
                   help=f"scene to render: {', '.join(SPLITS)} or 'all'; repeatable (default: "
                        "synth_loop). With --trajectory: the name of the custom scene")  # fmt: skip
    p.add_argument("--sequences", action=ListAction,
                   help="only these sequences of the scene, space- or comma-separated")
    p.add_argument("--trajectory", action="append", default=[], metavar="FILE",
                   help="a _tR/_tq pose file to render along (repeatable): makes a custom scene "
                        "with one sequence per file, the town built around the first")  # fmt: skip
    p.add_argument("--trajectory-dir",
                   help="folder of the RobotCar Loop trajectories for synth_robotcar (default: "
                        "$ROBUSTLOC_ROBOTCAR_POSES; without either, a procedural "
                        "RobotCar-like loop)")  # fmt: skip
    p.add_argument("--image-size", type=int, default=128, help="short side in pixels (128)")
    p.add_argument("--aspect", type=float, default=4.0 / 3.0, help="width / height (4/3)")
    p.add_argument("--supersample", type=int, default=1,
                   help="samples per pixel along each axis (1; 2 for smoother edges, 4x slower)")
    p.add_argument("--seed", type=int, default=0, help="world seed (0)")
    p.add_argument("--workers", type=int,
                   help="render in this many processes (0: in this process; default: one per "
                        "CPU core up to 8, or 0 when a GPU renders)")  # fmt: skip
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads per rendering process (1)")
    p.add_argument("--batch-size", type=int, default=16, help="frames rendered at once (16)")
    p.add_argument("--device", help="torch device (default: cuda if available, else cpu)")
    p.add_argument("--max-frames", type=int,
                   help="only the first N frames of each sequence (a quick look)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace finished synthetic sequences whose settings differ")
    p.add_argument("--describe", action="store_true",
                   help="print the scene plan (towns, conditions, frame counts) and exit")
    p.add_argument("--figure", metavar="DIR",
                   help="write the documentation figures (frames.png, map.png) of the scene "
                        "into DIR instead of generating it")  # fmt: skip
    p.add_argument("--no-progress", action="store_true")
    return p


def _scenes(args: argparse.Namespace) -> list[str]:
    names = args.scene or ["synth_loop"]
    if "all" in names:
        return list(SPLITS)
    return names


def run(args: argparse.Namespace) -> int:
    from robustloc.data.synthetic.generate import generate_scene
    from robustloc.data.synthetic.scenes import describe, plan_scene

    if args.trajectory and (args.scene is None or len(args.scene) != 1):
        raise ValueError("--trajectory needs exactly one --scene NAME for the custom scene")
    for scene in _scenes(args):
        if args.describe or args.figure:
            plan = plan_scene(scene, args.seed, args.trajectory_dir, args.trajectory or None)
            if args.describe:
                print(describe(plan))
            if args.figure:
                _figures(plan, Path(args.figure), args)
            continue
        start = time.perf_counter()
        out = generate_scene(
            args.root, scene, args.image_size, seed=args.seed, sequences=args.sequences,
            trajectory_dir=args.trajectory_dir, trajectories=args.trajectory or None,
            aspect=args.aspect, supersample=args.supersample, batch_size=args.batch_size,
            workers=args.workers,
            device=args.device, threads=args.threads, max_frames=args.max_frames,
            overwrite=args.overwrite,
            progress=not args.no_progress,
        )  # fmt: skip
        print(f"{out}: ready ({time.perf_counter() - start:.1f} s)")
    return 0


def _figures(plan, folder: Path, args: argparse.Namespace) -> None:
    from robustloc.data.synthetic.figure import frame_strip, save_png, town_map

    folder.mkdir(parents=True, exist_ok=True)
    names = [s.name for s in plan.sequences]
    if plan.scene == "synth_loop_hard":
        names = ["train_a", "test_relit", "test_fog"]
    strip = frame_strip(plan, names[:3], image_size=args.image_size, device=args.device)
    for path in (save_png(folder / f"{plan.scene}_frames.png", strip),
                 save_png(folder / f"{plan.scene}_map.png", town_map(plan))):  # fmt: skip
        print(f"{path}: {path.stat().st_size / 1024:.0f} KB")


def prepare_synthetic_cli(argv: list[str] | None = None) -> int:
    """Entry point of ``robustloc-prepare synthetic``; returns the exit status."""
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return run(args)
    except (OSError, ValueError, KeyError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted (run again to resume)", file=sys.stderr)
        return 130
