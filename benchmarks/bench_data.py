"""Windows per second the PoseDataModule delivers vs the network's training windows per second.

Writes a small prepared scene of random 128 x 170 images (the RobotCar aspect) into a temporary
folder, then, on this machine, in one run:

1. times the training loader (augmentation ``more``, ``num_workers`` workers) for N = 5 and 11;
2. times RobustLoc training steps (forward, loss, backward, Adam) on batches of the same shape;

and prints both in windows per second and their ratio (> 1: the loader keeps up). The two are
measured one after the other, not concurrently, so each gets the whole machine.

    python benchmarks/bench_data.py [--batch-size 8] [--workers 2] [--device cpu|cuda]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from robustloc.data.datamodule import PoseDataModule
from robustloc.data.layout import write_sequence_meta
from robustloc.data.poses import write_prepared_poses

SEQUENCES = {"train_a": 300, "train_b": 300, "test_a": 50}


def write_scene(root: Path, height: int = 128, width: int = 170) -> None:
    rng = np.random.default_rng(0)
    for index, (name, n) in enumerate(SEQUENCES.items()):
        seq_dir = root / "bench" / name
        (seq_dir / "images").mkdir(parents=True)
        stamps = 10**15 + index * 10**9 + np.arange(n, dtype=np.int64) * 66_667
        base = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        for k, ts in enumerate(stamps):
            img = np.roll(base, 3 * k, axis=1) // 2 + rng.integers(0, 128, base.shape, np.uint8)
            Image.fromarray(img).save(seq_dir / "images" / f"{ts}.png")
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:, 0, 3] = 5736000 + 0.3 * np.arange(n) + 5 * index
        write_prepared_poses(seq_dir / "poses.txt", stamps, poses)
        write_sequence_meta(seq_dir, {"source": "bench", "image_size": [height, width],
                                      "camera": None})


def loader_rate(root: Path, n_frames: int, batch_size: int, workers: int, batches: int) -> float:
    dm = PoseDataModule(str(root), "bench", ["train_a", "train_b"], ["test_a"], n_frames=n_frames,
                        batch_size=batch_size, num_workers=workers, augmentation="more")
    dm.setup("fit")
    it = iter(dm.train_dataloader())
    for _ in range(2):  # worker start-up and first batches
        next(it)
    start = time.perf_counter()
    for _ in range(batches):
        next(it)
    return batches * batch_size / (time.perf_counter() - start)


def network_rate(n_frames: int, batch_size: int, steps: int, device: str, backbone: str) -> float:
    from robustloc.losses import RobustLocLoss
    from robustloc.models import RobustLoc

    torch.manual_seed(0)
    model = RobustLoc(backbone=backbone).to(device).train()
    loss_fn = RobustLocLoss().to(device)
    opt = torch.optim.Adam(list(model.parameters()) + list(loss_fn.parameters()), lr=2e-4)
    d = model.rotation.dim
    x = torch.randn(batch_size, n_frames, 3, 128, 128, device=device)
    t = torch.randn(batch_size, n_frames, 3, device=device)
    r = torch.randn(batch_size, n_frames, d, device=device) * 0.1

    def step() -> None:
        opt.zero_grad(set_to_none=True)
        total, _ = loss_fn(model(x), t, r)
        total.backward()
        opt.step()

    step()
    if device == "cuda":
        torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    if device == "cuda":
        torch.cuda.synchronize()
    return steps * batch_size / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--batches", type=int, default=12, help="loader batches timed")
    parser.add_argument("--steps", type=int, default=3, help="training steps timed")
    parser.add_argument("--backbone", default="resnet34")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = parser.parse_args()
    print(f"torch threads {torch.get_num_threads()}, device {args.device}, "
          f"batch {args.batch_size}, loader workers {args.workers}, backbone {args.backbone}")
    with tempfile.TemporaryDirectory() as tmp:
        write_scene(Path(tmp))
        print(f"{'N':>3} {'loader win/s':>13} {'train win/s':>12} {'train steps/s':>14} "
              f"{'ratio':>7}")
        for n in (5, 11):
            load = loader_rate(Path(tmp), n, args.batch_size, args.workers, args.batches)
            train = network_rate(n, args.batch_size, args.steps, args.device, args.backbone)
            print(f"{n:>3} {load:>13.1f} {train:>12.2f} {train / args.batch_size:>14.3f} "
                  f"{load / train:>7.1f}")


if __name__ == "__main__":
    # The load says whether the figures had the machine to themselves.
    started = time.perf_counter()
    print(f"load average at start: {os.getloadavg()}")
    main()
    print(f"load average at end: {os.getloadavg()}, {time.perf_counter() - started:.0f} s in all")
