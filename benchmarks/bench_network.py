"""Latency and peak memory of RobustLoc against the bare backbone with a linear head.

For each window size N: the median latency of an eval-mode forward pass over one window
(B=1, N frames of S x S pixels) and of one training step (forward, loss, backward, Adam step),
for RobustLoc (paper defaults) and for the same ResNet with global pooling and one linear layer,
and their ratio. The project's goal: at N = 11 the diffusion blocks and decoders add at most 25%
to the backbone's forward time.

Timing: both models live in one worker process and their calls alternate, so that load from
other processes falls on both alike. Peak memory: each model in its own fresh worker process; on
CUDA ``torch.cuda.max_memory_allocated`` above the memory held before the call, on the CPU the
peak resident set size (VmHWM, reset through ``/proc/self/clear_refs``) above the resident size
before it. The training step's peak includes the gradients and Adam's state it allocates.

    python benchmarks/bench_network.py                       # N = 3 5 7 9 11, 128 px, CPU
    python benchmarks/bench_network.py --device cuda --repeats 20
    python benchmarks/bench_network.py --quick               # N = 3 5, 64 px, 2 repeats
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch import nn

from robustloc.losses import RobustLocLoss
from robustloc.models import ResNetBackbone, RobustLoc
from robustloc.models.backbone import BACKBONES

MODELS = ("robustloc", "backbone")


class BackboneLinear(nn.Module):
    """The reference point: ResNet, global average pooling, one linear layer per frame."""

    def __init__(self, backbone: str, out_dim: int) -> None:
        super().__init__()
        self.backbone = ResNetBackbone(backbone)
        self.fc = nn.Linear(self.backbone.channels[4], out_dim)

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        b, n = images.shape[:2]
        maps = self.backbone.run(images.flatten(0, 1), 0, 4)
        return {"L": self.fc(maps.mean(dim=(-2, -1))).unflatten(0, (b, n))}


def _proc_status(key: str) -> int | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


class PeakMemory:
    """Peak bytes above the level at ``start()``: CUDA allocator, or CPU resident set size."""

    def __init__(self, device: torch.device) -> None:
        self.device = device
        self.base = 0

    def start(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
            torch.cuda.reset_peak_memory_stats(self.device)
            self.base = torch.cuda.memory_allocated(self.device)
            return
        try:
            Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM to VmRSS
        except OSError:
            pass
        self.base = _proc_status("VmRSS") or 0

    def peak(self) -> int | None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
            return torch.cuda.max_memory_allocated(self.device) - self.base
        hwm = _proc_status("VmHWM")
        return None if hwm is None else hwm - self.base


class Case:
    """One model with its loss, optimiser and a random window of n frames."""

    def __init__(self, model_name: str, backbone: str, n: int, size: int, device: str) -> None:
        self.device = torch.device(device)
        torch.manual_seed(0)
        model = RobustLoc(backbone=backbone) if model_name == "robustloc" else None
        self.model = (model or BackboneLinear(backbone, 6)).to(self.device)
        self.loss = RobustLocLoss().to(self.device)
        params = [*self.model.parameters(), *self.loss.parameters()]
        self.optimizer = torch.optim.Adam(params, lr=1e-4)
        self.images = torch.randn(1, n, 3, size, size, device=self.device)
        self.target_t = torch.randn(1, n, 3, device=self.device)
        self.target_r = torch.randn(1, n, 3, device=self.device)

    def forward(self) -> None:
        self.model.eval()
        with torch.no_grad():
            self.model(self.images)

    def train_step(self) -> None:
        self.model.train()
        self.optimizer.zero_grad(set_to_none=True)
        total, _ = self.loss(self.model(self.images), self.target_t, self.target_r)
        total.backward()
        self.optimizer.step()

    def timed(self, fn: Callable[[], None]) -> float:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        start = time.perf_counter()
        fn()
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        return (time.perf_counter() - start) * 1e3


def measure_time(backbone: str, n: int, size: int, repeats: int, device: str) -> dict:
    """Median latency (ms) of a forward pass and of a training step, for both models."""
    cases = {name: Case(name, backbone, n, size, device) for name in MODELS}
    result: dict[str, dict[str, float]] = {name: {} for name in MODELS}
    for kind in ("forward", "train_step"):
        for case in cases.values():
            getattr(case, kind)()  # warm-up
        times: dict[str, list[float]] = {name: [] for name in MODELS}
        for _ in range(repeats):
            for name, case in cases.items():
                times[name].append(case.timed(getattr(case, kind)))
        for name in MODELS:
            result[name][kind] = statistics.median(times[name])
    return result


def measure_memory(model_name: str, backbone: str, n: int, size: int, device: str) -> dict:
    """Peak memory (bytes) of the first forward pass and of the first training step."""
    case = Case(model_name, backbone, n, size, device)
    memory = PeakMemory(case.device)
    memory.start()
    case.forward()
    forward_peak = memory.peak()
    memory.start()
    case.train_step()
    return {"forward": forward_peak, "train_step": memory.peak()}


def _in_worker(job: dict) -> dict:
    """Run one measurement in a fresh interpreter, so that each starts from a clean heap."""
    result = subprocess.run(
        [sys.executable, __file__, "--worker", json.dumps(job)],
        capture_output=True,
        text=True,
        check=False,
    )
    if result.returncode != 0:
        raise RuntimeError(f"benchmark worker {job} failed:\n{result.stderr.strip()}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def _mb(value: int | None) -> str:
    return "n/a" if value is None else f"{value / 2**20:.0f}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu", help="cpu or cuda (default: cpu)")
    parser.add_argument("--backbone", default="resnet34", choices=BACKBONES)
    parser.add_argument("--n-frames", type=int, nargs="+", default=[3, 5, 7, 9, 11])
    parser.add_argument("--size", type=int, default=128, help="image side in pixels")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls; the median is shown")
    parser.add_argument("--threads", type=int, help="torch CPU threads (default: torch's own)")
    parser.add_argument("--quick", action="store_true", help="N = 3 5, 64 px, 2 repeats")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        job = json.loads(args.worker)
        torch.set_num_threads(job.pop("threads"))
        what = measure_time if job.pop("what") == "time" else measure_memory
        print(json.dumps(what(**job)))
        return
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error("--device cuda: no CUDA device is available")
    if args.quick:
        args.n_frames, args.size, args.repeats = [3, 5], 64, 2

    threads = args.threads or torch.get_num_threads()
    print(
        f"RobustLoc ({args.backbone}, paper defaults) vs {args.backbone} + linear head; device "
        f"{args.device} (torch threads {threads}); {args.size}x{args.size} px; "
        f"one window (B=1) per call; median of {args.repeats} timed calls after one warm-up"
    )
    header = (
        "| N | fwd RobustLoc ms | fwd backbone ms | fwd ratio | train RobustLoc ms "
        "| train backbone ms | train ratio | fwd peak MB R / B | train peak MB R / B |"
    )
    print(header)
    print("|" + "---|" * header.count(" |"))
    for n in args.n_frames:
        job = {"backbone": args.backbone, "n": n, "size": args.size, "device": args.device}
        job["threads"] = threads
        t = _in_worker({**job, "what": "time", "repeats": args.repeats})
        mem = {name: _in_worker({**job, "what": "memory", "model_name": name}) for name in MODELS}
        ours, base = t["robustloc"], t["backbone"]
        print(
            f"| {n} | {ours['forward']:.1f} | {base['forward']:.1f} "
            f"| {ours['forward'] / base['forward']:.3f} "
            f"| {ours['train_step']:.1f} | {base['train_step']:.1f} "
            f"| {ours['train_step'] / base['train_step']:.3f} "
            f"| {_mb(mem['robustloc']['forward'])} / {_mb(mem['backbone']['forward'])} "
            f"| {_mb(mem['robustloc']['train_step'])} / {_mb(mem['backbone']['train_step'])} |",
            flush=True,
        )


if __name__ == "__main__":
    # The load says whether the figures had the machine to themselves.
    started = time.perf_counter()
    print(f"load average at start: {os.getloadavg()}")
    main()
    print(f"load average at end: {os.getloadavg()}, {time.perf_counter() - started:.0f} s in all")
