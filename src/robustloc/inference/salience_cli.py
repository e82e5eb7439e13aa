"""``robustloc-salience`` (``python -m robustloc.inference.salience_cli``): salience maps of
trained checkpoints on test frames, as overlays, and on synthetic scenes each class's share of
the salience against its share of the pixels.

::

    robustloc-salience --checkpoint runs/robustloc/checkpoints/last.ckpt \\
        --checkpoint runs/single/checkpoints/last.ckpt --frames 16 --out salience/

Networks and test windows are rebuilt as by ``robustloc-robustness`` (from the checkpoint, or
``--root``, ``--scene``, ``--sequences``). ``--frames`` test frames, evenly spaced over the test
sequences, are scored; written to ``--out``: ``<name>/<sequence>_<timestamp>.png`` (the frame
and its salience, side by side), ``salience.json`` and ``salience.md`` (the class table, when
every frame is synthetic). The method is in :mod:`robustloc.inference.salience`; see
``docs/robustness.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from robustloc.atomic import atomic_write
from robustloc.options import add_checkpoint_arguments, named_checkpoints

if TYPE_CHECKING:
    import numpy as np

__all__ = ["main", "share_table"]


def share_table(shares: dict[str, dict[str, dict[str, float]]]) -> str:
    """Markdown: a row per class; per model its pixel share, salience share and their ratio."""
    names = list(shares)
    classes = list(dict.fromkeys(c for s in shares.values() for c in s))
    head = "| class | " + " | ".join(f"{n}: pixels | {n}: salience | {n}: ratio" for n in names)
    lines = [head + " |", "| --- |" + " ---: | ---: | ---: |" * len(names)]
    for c in classes:
        cells = []
        for n in names:
            row = shares[n].get(c, {"pixels": 0.0, "salience": 0.0})
            ratio = row["salience"] / row["pixels"] if row["pixels"] > 0 else float("nan")
            cells += [f"{100 * row['pixels']:.1f} %", f"{100 * row['salience']:.1f} %",
                      f"{ratio:.2f}"]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="robustloc-salience",
        description="Salience maps (gradient x input) of trained checkpoints, as overlays, and "
                    "each class's share of the salience on synthetic scenes.")
    add_checkpoint_arguments(p, several=True, test_data=True)
    p.add_argument("--frames", type=int, default=8,
                   help="test frames to score, evenly spaced (default 8)")
    p.add_argument("--batch", type=int, default=4, help="windows per backward pass")
    p.add_argument("--trajectory-dir",
                   help="RobotCar trajectories of a synth_robotcar scene (for its labels)")
    p.add_argument("--no-labels", action="store_true",
                   help="overlays only, no class table (also for non-synthetic data)")
    p.add_argument("--out", default="salience", help="output folder (default: salience/)")
    return p


def _is_synthetic(seq) -> bool:
    return seq.meta.get("source") == "synthetic"


def _render_missing(dataset, items: np.ndarray, cache: dict, trajectory_dir: str | None) -> None:
    """Render the labels of the centre frames of ``items`` not in ``cache`` (one scene plan and
    renderer per sequence)."""
    from robustloc.data.synthetic.labels import render_labels

    wanted: dict[int, list[int]] = {}
    for i in items.tolist():
        seq_id, frames = dataset.window(i)
        frame = int(frames[dataset.n_frames // 2])
        if (str(dataset.sequences[seq_id].path), frame) not in cache:
            wanted.setdefault(seq_id, []).append(frame)
    for seq_id, frames in wanted.items():
        path = dataset.sequences[seq_id].path
        for frame, labels in zip(frames, render_labels(path, frames, trajectory_dir),
                                 strict=True):
            cache[(str(path), frame)] = labels


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``robustloc-salience``; returns the exit status."""
    args = _parser().parse_args(argv)
    # Imported after parsing: --help and argument errors answer without loading torch.
    import numpy as np
    import torch

    from robustloc.data.images import save_png
    from robustloc.data.synthetic.labels import CLASSES
    from robustloc.inference.checkpoint import build_test_dataset, load_checkpoint
    from robustloc.inference.salience import (
        METHOD,
        class_shares,
        input_gradient_salience,
        labels_to_input,
        overlay,
        unnormalise,
    )

    device = args.device or ("cuda" if torch.cuda.is_available() else "cpu")
    out = Path(args.out)
    try:
        if args.frames < 1 or args.batch < 1:
            raise ValueError("--frames and --batch: expected positive integers")
        models = named_checkpoints(args)
        names = [name for name, _, _ in models]
        sequences = args.sequences or None
        raw_labels: dict[tuple[str, int], np.ndarray] = {}
        shares, frames_used = {}, []
        for name, ckpt, cfg in models:
            loaded = load_checkpoint(ckpt, cfg, device)
            dataset, described = build_test_dataset(loaded, args.root, args.scene, sequences)
            items = np.unique(np.linspace(0, len(dataset) - 1, args.frames).round().astype(int))
            labelled = not args.no_labels and all(_is_synthetic(s) for s in dataset.sequences)
            if labelled:
                _render_missing(dataset, items, raw_labels, args.trajectory_dir)
            maps, labels = [], []
            centre = dataset.n_frames // 2
            for lo in range(0, len(items), args.batch):
                chunk = items[lo:lo + args.batch]
                batch = [dataset[int(i)] for i in chunk]
                windows = torch.stack([b["images"] for b in batch])
                salience = input_gradient_salience(loaded.model, windows)
                for b, image, s in zip(batch, unnormalise(windows[:, centre]), salience,
                                       strict=True):
                    seq = dataset.sequences[int(b["sequence"])]
                    stamp, frame = int(b["timestamps"][centre]), int(b["frames"][centre])
                    save_png(out / name / f"{seq.name}_{stamp}.png", overlay(image, s.numpy()))
                    maps.append(s.numpy())
                    if name == names[0]:
                        frames_used.append({"sequence": seq.name, "timestamp": stamp})
                    if labelled:
                        labels.append(labels_to_input(raw_labels[(str(seq.path), frame)][None],
                                                      described["image_size"],
                                                      described["crop_size"])[0])
            if labelled:
                shares[name] = class_shares(np.stack(maps), np.stack(labels), CLASSES)
    except (OSError, ValueError, KeyError) as err:
        print(f"robustloc-salience: {err}", file=sys.stderr)
        return 2
    record = {"method": METHOD, "frames": frames_used,
              "checkpoints": {name: str(ckpt) for name, ckpt, _ in models},
              "class_shares": shares}
    atomic_write(out / "salience.json", json.dumps(record, indent=2) + "\n")
    if shares:
        atomic_write(out / "salience.md", f"Method: {METHOD}; {len(frames_used)} frames.\n\n"
                     + share_table(shares))
        print(share_table(shares))
    print(f"robustloc-salience: {len(names)} model(s), {len(frames_used)} frames -> {out}",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
